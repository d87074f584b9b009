"""Calibration from free-air data: payload (mass, COG, offsets), sensor mount, bias drift.

See ``docs/wrench.md`` for the procedure a lab should follow.
"""

from surfid.calibration.mount import MOUNT_PARAMETERS, MountFit, fit_mount
from surfid.calibration.observability import Resolution, Unobservable
from surfid.calibration.payload import (
    PAYLOAD_PARAMETERS,
    PayloadCalibration,
    PayloadFit,
    calibrate_payload,
    fit_payload,
    payload_residuals,
)
from surfid.calibration.selection import SampleSelection, select_quasi_static
from surfid.calibration.thesis import ThesisPayloadEstimate, thesis_payload
from surfid.wrench.bias import (
    BiasDrift,
    estimate_bias_drift,
    free_air_mask,
    remove_bias_drift,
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
