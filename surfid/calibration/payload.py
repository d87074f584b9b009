"""Payload identification (mass, centre of gravity, sensor offsets) from free-air data.

Any log will do: quasi-static samples in free air are selected automatically
(:func:`select_quasi_static`), then a linear least-squares problem is solved
(:func:`fit_payload`), the formulation of the established F/T calibration
tools (ft_calib, the KIT force_torque_sensor package): with ``g_S = R_S^T g``
the gravitational acceleration in S,

.. math::

    f = m\\,g_S + f_0, \\qquad \\tau = (m c) \\times g_S + \\tau_0

ten unknowns ``m, m c (3), f_0 (3), tau_0 (3)``, linear in them. The log holds
``true - reset`` (the sensor was zeroed at the reset pose), so the constant
reset wrench folds into the offsets: ``f_0 = b_f - m g_S(q_reset)`` and
``tau_0 = b_tau - (m c) x g_S(q_reset)`` with ``b`` the sensor bias beyond the
reset convention. ``b`` (:attr:`PayloadFit.bias`) is what
:func:`surfid.wrench.gravity.compensate_gravity` takes as ``offset``; it is near zero
when the reset convention holds and the sensor has not drifted.

Unlike those tools, this one checks observability (:class:`Resolution`):
parameters with a large component in the numerical null space of the
design matrix (the poses do not excite them), or whose standard error
exceeds a resolution (the statistical near-null space: barely excited), are
reported as unobservable (NaN, with the reason) instead of printing a
plausible but arbitrary number. The thesis' own method (section 3.4, eqs. 5-6)
is computed side by side (:func:`thesis_payload`), and optionally a small
rotation of the sensor mount (:func:`fit_mount`). See ``docs/wrench.md``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from surfid._records import frozen, json_floats
from surfid.calibration.mount import MOUNT_PARAMETERS, MountFit, fit_mount
from surfid.calibration.observability import Resolution, Unobservable
from surfid.calibration.payload_fit import (
    PAYLOAD_PARAMETERS,
    PayloadFit,
    fit_payload,
    payload_residuals,
)
from surfid.calibration.selection import SampleSelection, select_quasi_static
from surfid.calibration.thesis import ThesisPayloadEstimate, thesis_payload
from surfid.errors import CalibrationError
from surfid.io.records import ProbeLog
from surfid.robot.model import Payload, RobotModel
from surfid.wrench.gravity import WRENCH_LABELS


def _noise_from_stretches(w: NDArray[np.float64], groups, keep) -> NDArray[np.float64]:
    """Per-channel white-noise level from first differences (MAD), shape (6,).

    ``groups`` index the samples where ``keep`` is true.
    """
    w = w[keep]
    est = []
    weights = []
    for a, b in groups:
        if b - a < 10:
            continue
        d = np.diff(w[a:b], axis=0)
        mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
        est.append(1.4826 * mad / math.sqrt(2.0))
        weights.append(b - a)
    if not est:
        return np.full(6, np.nan)
    est_a = np.array(est)
    order = np.argsort(est_a, axis=0)
    # weighted median over stretches
    out = np.empty(6)
    wts = np.array(weights, dtype=float)
    for c in range(6):
        o = order[:, c]
        cum = np.cumsum(wts[o])
        out[c] = est_a[o[np.searchsorted(cum, cum[-1] / 2)], c]
    return out


@dataclass(frozen=True, slots=True, kw_only=True)
class PayloadCalibration:
    """Everything :func:`calibrate_payload` found.

    Attributes
    ----------
    fit : PayloadFit
        The 10-unknown least-squares fit.
    selection : SampleSelection
    noise : ndarray, shape (6,)
        Sensor noise estimated from first differences within the selected
        stretches [N, N·m].
    thesis : ThesisPayloadEstimate or None
        The thesis' method on the per-stretch medians.
    mount : MountFit or None
        With ``mount=True``.
    nominal : Payload
        The robot file's payload, for comparison.
    source : str
        Where the data came from.
    """

    fit: PayloadFit
    selection: SampleSelection
    noise: NDArray[np.float64]
    thesis: ThesisPayloadEstimate | None
    mount: MountFit | None
    nominal: Payload
    source: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "noise", frozen(self.noise))

    @property
    def residual_to_noise(self) -> NDArray[np.float64]:
        """Residual RMS over noise per channel, shape (6,) (about 1 if the model fits)."""
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.fit.residual_rms / self.noise

    def to_dict(self) -> dict:
        """JSON-ready dict (SI)."""
        return {
            "source": self.source,
            "fit": self.fit.to_dict(),
            "selection": self.selection.to_dict(),
            "noise": dict(zip(WRENCH_LABELS, json_floats(self.noise), strict=True)),
            "residual_to_noise": dict(zip(WRENCH_LABELS, json_floats(self.residual_to_noise),
                                          strict=True)),
            "thesis": None if self.thesis is None else self.thesis.to_dict(),
            "mount": None if self.mount is None else self.mount.to_dict(),
            "nominal": {"mass_kg": self.nominal.mass, "cog_m": self.nominal.cog.tolist(),
                        "gravity_m_s2": self.nominal.gravity},
        }

    def to_toml(self) -> str:
        """``[payload]`` section (see :meth:`PayloadFit.to_toml`)."""
        return self.fit.to_toml(self.source)


def calibrate_payload(
    robot: RobotModel,
    logs: ProbeLog | Sequence[ProbeLog],
    *,
    mount: bool = False,
    outlier_sigma: float = 5.0,
    max_iter: int = 10,
    resolution: Resolution | None = None,
    **selection_options,
) -> PayloadCalibration:
    """Identify the payload from the free-air samples of one or more runs.

    Selects quasi-static free-air samples in every run
    (:func:`select_quasi_static`, whose keyword options pass through), fits
    :func:`fit_payload` and refits without samples whose residual exceeds
    ``outlier_sigma`` robust standard deviations in any channel (contacts the
    nominal test missed, bumps), until nothing changes. One set of offsets is
    fitted for all runs (the sensor is assumed not re-zeroed between them).

    Parameters
    ----------
    robot : RobotModel
    logs : ProbeLog or sequence of ProbeLog
    mount : bool
        Also estimate a sensor-mount rotation (:func:`fit_mount`).
    outlier_sigma : float
        Robust rejection threshold.
    max_iter : int
        Refit iterations at most.
    resolution : Resolution, optional
        When a parameter counts as determined (:func:`fit_payload`).
    **selection_options
        ``max_speed``, ``max_accel``, ``smooth``, ``settle``,
        ``min_duration``, ``contact_force``, ``payload``.

    Returns
    -------
    PayloadCalibration

    Raises
    ------
    CalibrationError
        If fewer than 20 quasi-static free-air samples are found.
    SensorFaultError
        A run has a stuck or clipped sensor channel or a frozen joint
        (:func:`surfid.io.faults.check_faults`).
    """
    from surfid.io.faults import check_faults

    runs = [logs] if isinstance(logs, ProbeLog) else list(logs)
    if not runs:
        raise CalibrationError("no runs given")
    check_faults(runs, robot, action="calibrate the payload")
    sels = [
        select_quasi_static(robot, log.t, log.q, log.wrench, log.valid, run=i,
                            **selection_options)
        for i, log in enumerate(runs)
    ]
    # every quiet candidate, with the contact-free selection as the first inlier set
    q = np.concatenate([log.q[s.candidates] for log, s in zip(runs, sels, strict=True)])
    w = np.concatenate([log.wrench[s.candidates] for log, s in zip(runs, sels, strict=True)])
    keep = np.concatenate([s.mask[s.candidates] for s in sels])
    flagged = np.concatenate([s.contact[s.candidates] for s in sels])
    # position of each candidate in its run, offset so runs never touch
    pos = np.concatenate([np.flatnonzero(s.candidates) + 2 * i
                          + sum(x.n_total for x in sels[:i]) for i, s in enumerate(sels)])
    n = q.shape[0]
    total = sum(s.n_total for s in sels)
    n_inv = sum(s.n_invalid for s in sels)
    n_mov = sum(s.n_moving for s in sels)
    if np.count_nonzero(keep) < 20:
        raise CalibrationError(
            f"only {np.count_nonzero(keep)} quasi-static free-air samples among {total} "
            f"({n_mov} moving, {sum(s.n_contact for s in sels)} in contact, {n_inv} invalid); "
            "need at least 20: record a few seconds at rest in several orientations"
        )
    # candidate stretches (contiguous in their run) within the concatenation
    starts = np.flatnonzero(np.r_[True, np.diff(pos) > 1])
    ends = np.r_[starts[1:], n]
    noise = _noise_from_stretches(w, _groups_of(keep, starts, ends), keep)
    sigma = None if not np.all(np.isfinite(noise)) else noise

    def fit_on(mask):
        return fit_payload(robot, q[mask], w[mask], channel_sigma=sigma,
                           groups=_groups_of(mask, starts, ends), resolution=resolution)

    for _ in range(max(int(max_iter), 1)):
        fit = fit_on(keep)
        res = payload_residuals(robot, fit, q, w)
        centre = np.median(res[keep], axis=0)
        rob = 1.4826 * np.median(np.abs(res[keep] - centre), axis=0)
        rob = np.maximum(rob, np.array([1e-3] * 3 + [1e-5] * 3))
        new_keep = np.all(np.abs(res - centre) <= outlier_sigma * rob, axis=1)
        if np.array_equal(new_keep, keep) or np.count_nonzero(new_keep) < 20:
            break
        keep = new_keep
    else:  # iterations used up: fit the last sample set
        fit = fit_on(keep)
    # per-stretch medians for the thesis' method
    groups = _groups_of(keep, starts, ends)
    qk, wk = q[keep], w[keep]
    pose_q = np.array([np.median(qk[a:b], axis=0) for a, b in groups])
    pose_w = np.array([np.median(wk[a:b], axis=0) for a, b in groups])
    thesis = thesis_payload(robot, pose_q, pose_w) if len(pose_q) else None
    mount_fit = fit_mount(robot, qk, wk, resolution=resolution) if mount else None
    # final masks over all samples of all runs
    mask = np.zeros(total, bool)
    contact = np.concatenate([s.contact for s in sels])
    cand_all = np.concatenate([s.candidates for s in sels])
    idx = np.flatnonzero(cand_all)
    mask[idx[keep]] = True
    contact[idx[keep]] = False  # re-admitted: the fitted payload explains them
    n_contact = int(np.count_nonzero(contact))
    n_outliers = int(np.count_nonzero(~keep & ~flagged))
    readmitted = int(np.count_nonzero(keep & flagged))
    messages = [m for s in sels for m in s.messages]
    if readmitted:
        messages.append(f"{readmitted} samples rejected by the nominal contact test fit the "
                        "identified payload and were re-admitted")
    n_sel = int(np.count_nonzero(mask))
    selection = SampleSelection(
        mask=mask,
        candidates=cand_all,
        contact=contact,
        run=np.concatenate([s.run for s in sels]),
        n_total=total,
        n_invalid=n_inv,
        n_moving=n_mov,
        n_contact=n_contact,
        n_edges=total - n_inv - n_mov - n_contact - n_outliers - n_sel,
        n_outliers=n_outliers,
        n_selected=n_sel,
        ranges=tuple(r for s in sels for r in s.ranges),
        max_speed=sels[0].max_speed,
        max_accel=sels[0].max_accel,
        contact_force=sels[0].contact_force,
        messages=tuple(messages),
    )
    source = ", ".join(sorted({log.source for log in runs if log.source}))
    return PayloadCalibration(
        fit=fit, selection=selection, noise=noise, thesis=thesis, mount=mount_fit,
        nominal=selection_options.get("payload") or robot.payload, source=source,
    )


def _groups_of(keep, starts, ends) -> list[tuple[int, int]]:
    """Stretches (over the samples where ``keep`` is true) of the original stretches."""
    idx = np.flatnonzero(keep)
    out = []
    for a, b in zip(starts, ends, strict=True):
        lo, hi = np.searchsorted(idx, [a, b])
        if hi > lo:
            out.append((int(lo), int(hi)))
    return out


__all__ = [
    "MOUNT_PARAMETERS",
    "PAYLOAD_PARAMETERS",
    "MountFit",
    "PayloadCalibration",
    "PayloadFit",
    "Resolution",
    "SampleSelection",
    "ThesisPayloadEstimate",
    "Unobservable",
    "calibrate_payload",
    "fit_mount",
    "fit_payload",
    "payload_residuals",
    "select_quasi_static",
    "thesis_payload",
]
