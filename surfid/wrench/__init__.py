"""Stage 3, the wrench: gravity compensation, free air, sensor-offset drift, filtering.

Everything that turns the sensor's raw wrench into the contact wrench lives
here (``docs/architecture.md``): :mod:`~surfid.wrench.gravity` (payload
gravity, tip and base-frame wrenches, raw sensor axes),
:mod:`~surfid.wrench.filtering` (zero-phase low-pass),
:mod:`~surfid.wrench.free_air` and :mod:`~surfid.wrench.bias` (which samples
are free air, and the offset drift measured on them). The package namespace
keeps the functions ``surfid.wrench`` had when it was one module.
"""

from surfid.wrench.gravity import (
    WRENCH_LABELS,
    compensate_gravity,
    contact_wrench_at_tip,
    contact_wrench_in_base,
    gravcomp_thesis,
    gravity_in_sensor,
    gravity_wrench,
    raw_from_wrench,
    reset_wrench,
    tip_compression,
    wrench_from_raw,
)

__all__ = [
    "WRENCH_LABELS",
    "compensate_gravity",
    "contact_wrench_at_tip",
    "contact_wrench_in_base",
    "gravcomp_thesis",
    "gravity_in_sensor",
    "gravity_wrench",
    "raw_from_wrench",
    "reset_wrench",
    "tip_compression",
    "wrench_from_raw",
]
