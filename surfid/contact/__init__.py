"""Contact segmentation and per-sample contact geometry of probing runs.

:func:`segment_contacts` finds the contacts in the filtered contact wrench
(hysteresis on the normal force, transient and lift-off trimming);
:func:`contact_geometry` turns poses and forces into tip-ball centres, contact
points, outward normals and weights for the fitters. See ``docs/contact.md``.
"""

from surfid.contact.geometry import (
    DEFAULT_FORCE_SCALE,
    DEFAULT_MAX_DISAGREEMENT,
    DEFAULT_MAX_TURN_RATE,
    DEFAULT_SPEED_SCALE,
    DEFAULT_VELOCITY_CUTOFF_HZ,
    ESTIMATORS,
    ContactGeometry,
    Estimator,
    contact_geometry,
    savgol_window,
    tip_velocity,
)
from surfid.contact.segment import (
    DEFAULT_ENTER_FORCE,
    DEFAULT_EXIT_FORCE,
    DEFAULT_MIN_DURATION,
    DEFAULT_SETTLE_BAND,
    DEFAULT_SETTLE_TIME,
    DEFAULT_TAIL_TIME,
    ContactSegment,
    ContactSegmentation,
    SegmentParams,
    filtered_contact_wrench,
    hysteresis,
    segment_contacts,
)

__all__ = [
    "DEFAULT_ENTER_FORCE",
    "DEFAULT_EXIT_FORCE",
    "DEFAULT_FORCE_SCALE",
    "DEFAULT_MAX_DISAGREEMENT",
    "DEFAULT_MAX_TURN_RATE",
    "DEFAULT_MIN_DURATION",
    "DEFAULT_SETTLE_BAND",
    "DEFAULT_SETTLE_TIME",
    "DEFAULT_SPEED_SCALE",
    "DEFAULT_TAIL_TIME",
    "DEFAULT_VELOCITY_CUTOFF_HZ",
    "ESTIMATORS",
    "ContactGeometry",
    "ContactSegment",
    "ContactSegmentation",
    "Estimator",
    "SegmentParams",
    "contact_geometry",
    "filtered_contact_wrench",
    "hysteresis",
    "savgol_window",
    "segment_contacts",
    "tip_velocity",
]
