"""Deprecated alias of :mod:`surfid.io.records` (moved there in surfid 0.2; kept for one release).

``import surfid.session`` still works and warns; import from :mod:`surfid.io.records` instead
(``docs/architecture.md`` lists where every module went).
"""

import warnings

from surfid.io.records import (
    Note,
    NoteKind,
    ProbeLog,
)

warnings.warn(
    "surfid.session moved to surfid.io.records; the old name goes away in the next release",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = [
    "Note",
    "NoteKind",
    "ProbeLog",
]
