"""Work-cell calibration: object frames of the identified surfaces, nominal comparison, cell files.

:mod:`~surfid.cell.frames` builds each surface's object frame and compares it
with a nominal placement; :mod:`~surfid.cell.files` writes the frames as
``cell.toml``, an ABB RAPID module and ROS 2 static transforms
(``docs/fit.md``, "Work-cell calibration").
"""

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
