"""Calibration from free-air data: payload (mass, COG, offsets), sensor mount, bias drift.

See ``docs/wrench.md`` for the procedure a lab should follow.
"""

from surfid.calibration.bias import (
    BiasDrift,
    estimate_bias_drift,
    free_air_mask,
    remove_bias_drift,
)
from surfid.calibration.payload import (
    MOUNT_PARAMETERS,
    PAYLOAD_PARAMETERS,
    MountFit,
    PayloadCalibration,
    PayloadFit,
    Resolution,
    SampleSelection,
    ThesisPayloadEstimate,
    Unobservable,
    calibrate_payload,
    fit_mount,
    fit_payload,
    payload_residuals,
    select_quasi_static,
    thesis_payload,
)

__all__ = [
    "MOUNT_PARAMETERS",
    "PAYLOAD_PARAMETERS",
    "BiasDrift",
    "MountFit",
    "PayloadCalibration",
    "PayloadFit",
    "Resolution",
    "SampleSelection",
    "ThesisPayloadEstimate",
    "Unobservable",
    "calibrate_payload",
    "estimate_bias_drift",
    "fit_mount",
    "fit_payload",
    "free_air_mask",
    "payload_residuals",
    "remove_bias_drift",
    "select_quasi_static",
    "thesis_payload",
]
