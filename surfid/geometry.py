"""Deprecated alias of :mod:`surfid.fit.primitives` (moved in surfid 0.2; kept for one release).

``import surfid.geometry`` still works and warns; import from :mod:`surfid.fit.primitives` instead
(``docs/architecture.md`` lists where every module went).
"""

import warnings

from surfid.fit.primitives import (
    KINDS,
    Cylinder,
    Kind,
    Plane,
    Primitive,
    Sphere,
    primitive_from_dict,
)

warnings.warn(
    "surfid.geometry moved to surfid.fit.primitives; the old name goes away in the next release",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = [
    "KINDS",
    "Cylinder",
    "Kind",
    "Plane",
    "Primitive",
    "Sphere",
    "primitive_from_dict",
]
