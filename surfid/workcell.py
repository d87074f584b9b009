"""Deprecated alias of :mod:`surfid.cell.frames` (moved there in surfid 0.2; kept for one release).

``import surfid.workcell`` still works and warns; import from :mod:`surfid.cell.frames` instead
(``docs/architecture.md`` lists where every module went).
"""

import warnings

from surfid.cell.frames import (
    CELL_SCHEMA_VERSION,
    FREE_AXES,
    NominalError,
    NominalSurface,
    ObjectFrame,
    compare_to_nominal,
    frame_axes,
    frames_from_report,
    load_nominal,
    match_nominal,
    object_frame,
    rotation_vector,
)

warnings.warn(
    "surfid.workcell moved to surfid.cell.frames; the old name goes away in the next release",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = [
    "CELL_SCHEMA_VERSION",
    "FREE_AXES",
    "NominalError",
    "NominalSurface",
    "ObjectFrame",
    "compare_to_nominal",
    "frame_axes",
    "frames_from_report",
    "load_nominal",
    "match_nominal",
    "object_frame",
    "rotation_vector",
]
