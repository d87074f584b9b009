"""Quasi-static free-air samples of a run, for the payload calibration.

:func:`select_quasi_static` keeps the samples where the joints are at rest
(speed and acceleration from a Savitzky-Golay fit of the joint angles) and the
nominal payload sees no contact; :class:`SampleSelection` records what was kept
and why the other samples were not. :func:`surfid.calibration.calibrate_payload`
runs it on every log. See ``docs/wrench.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._records import frozen
from surfid._validate import as_joints, as_wrench
from surfid.robot.model import Payload, RobotModel
from surfid.units import DEG
from surfid.wrench.bias import usable_samples as _usable_samples
from surfid.wrench.filtering import dilate_mask, stretches
from surfid.wrench.gravity import compensate_gravity


@dataclass(frozen=True, slots=True, kw_only=True)
class SampleSelection:
    """Which samples were used for the payload fit, and why the others were not.

    Attributes
    ----------
    mask : ndarray of bool, shape (n,)
        Selected samples, over all runs concatenated.
    candidates : ndarray of bool, shape (n,)
        Quiet samples before the contact test (:func:`calibrate_payload`
        re-admits those the fitted payload explains).
    contact : ndarray of bool, shape (n,)
        Samples judged in contact.
    run : ndarray of int, shape (n,)
        Run index of each sample.
    n_total, n_invalid, n_moving, n_contact, n_edges, n_outliers, n_selected : int
        Sample counts: all; invalid (NaN, flagged); moving (joint speed or
        acceleration above the limits); in contact (force after nominal
        compensation too large); dropped at the edges of quiet stretches or
        in stretches too short; rejected by the robust refit; kept.
    ranges : tuple of (int, float, float)
        ``(run, t_start, t_stop)`` [s] of every quasi-static free-air
        stretch (outliers of the robust refit are removed from ``mask``
        only).
    max_speed, max_accel : float
        Limits used [rad/s], [rad/s²].
    contact_force : float or None
        Force limit [N] of the contact test (None: not applied).
    messages : tuple of str
        Remarks, e.g. that the nominal contact test was skipped.
    """

    mask: NDArray[np.bool_]
    candidates: NDArray[np.bool_]
    contact: NDArray[np.bool_]
    run: NDArray[np.int_]
    n_total: int
    n_invalid: int
    n_moving: int
    n_contact: int
    n_edges: int
    n_outliers: int = 0
    n_selected: int
    ranges: tuple[tuple[int, float, float], ...]
    max_speed: float
    max_accel: float
    contact_force: float | None
    messages: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("mask", "candidates", "contact"):
            object.__setattr__(self, name, frozen(getattr(self, name), bool))
        object.__setattr__(self, "run", frozen(self.run, np.int_))
        object.__setattr__(self, "ranges", tuple(tuple(r) for r in self.ranges))
        object.__setattr__(self, "messages", tuple(self.messages))

    @property
    def duration(self) -> float:
        """Total duration of the selected stretches [s]."""
        return float(sum(b - a for _, a, b in self.ranges))

    def to_dict(self) -> dict:
        """JSON-ready dict (SI; the masks are left out)."""
        return {
            "n_total": self.n_total,
            "n_invalid": self.n_invalid,
            "n_moving": self.n_moving,
            "n_contact": self.n_contact,
            "n_edges": self.n_edges,
            "n_outliers": self.n_outliers,
            "n_selected": self.n_selected,
            "duration_s": self.duration,
            "ranges": [{"run": r, "t_start": a, "t_stop": b} for r, a, b in self.ranges],
            "max_speed_rad_s": self.max_speed,
            "max_accel_rad_s2": self.max_accel,
            "contact_force_N": self.contact_force,
            "messages": list(self.messages),
        }


def _quiet_runs(t, mask, settle: float, min_duration: float) -> list[tuple[int, int]]:
    """Index ranges of ``mask`` stretches, trimmed by ``settle`` [s] at both ends."""
    out = []
    for a, b in stretches(t, mask):
        lo = np.searchsorted(t, t[a] + settle, side="left") if settle > 0 else a
        hi = np.searchsorted(t, t[b - 1] - settle, side="right") if settle > 0 else b
        lo, hi = max(lo, a), min(hi, b)
        if hi - lo >= 2 and t[hi - 1] - t[lo] >= min_duration:
            out.append((int(lo), int(hi)))
    return out


def select_quasi_static(
    robot: RobotModel,
    t: ArrayLike,
    q: ArrayLike,
    wrench_s: ArrayLike,
    valid: ArrayLike | None = None,
    *,
    max_speed: float = 2.0 * DEG,
    max_accel: float = 2.0 * DEG,
    smooth: float = 0.25,
    settle: float = 0.2,
    min_duration: float = 0.3,
    contact_force: float | None = 3.0,
    payload: Payload | None = None,
    run: int = 0,
) -> SampleSelection:
    """Select quasi-static free-air samples of one run.

    Joint speed and acceleration come from a Savitzky-Golay fit (quadratic,
    ``smooth`` seconds wide; compact support, so a motion affects only its
    own window) of the joint angles in each gap-free stretch. A
    sample is quiet if every joint is slower than ``max_speed`` and
    accelerates less than ``max_accel`` (at ~1 m from the wrist 2°/s² gives
    inertial forces of ~0.25 N on 7 kg, below the sensor noise). Quiet
    stretches are trimmed by ``settle`` seconds at both ends and kept if at
    least ``min_duration`` long. Contact: with the nominal payload, samples
    whose compensated force differs from its median over the quiet samples
    by more than ``contact_force`` are rejected (skipped, with a message, if
    that would reject more than half: the nominal payload is then doubtful
    and the robust refit of :func:`calibrate_payload` must do the work,
    which also re-admits rejected samples the fitted payload explains).

    Parameters
    ----------
    robot : RobotModel
    t : array-like, shape (n,)
        Time [s].
    q : array-like, shape (n, 6)
        Joint angles [rad].
    wrench_s : array-like, shape (n, 6)
        Measured wrench in S, reset-zeroed [N, N·m].
    valid : array-like of bool, shape (n,), optional
    max_speed, max_accel : float
        [rad/s], [rad/s²].
    smooth : float
        Width [s] of the Savitzky-Golay window.
    settle, min_duration : float
        [s].
    contact_force : float or None
        [N]; None disables the nominal contact test.
    payload : Payload, optional
        Nominal payload for the contact test; default ``robot.payload``.
    run : int
        Run index recorded in the ranges.

    Returns
    -------
    SampleSelection
    """
    from scipy.signal import savgol_filter

    t = np.asarray(t, dtype=np.float64)
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    n = t.shape[0]
    if q.shape != (n, 6) or w.shape != (n, 6):
        raise ValueError(f"q, wrench_s: expected shape ({n}, 6), got {q.shape} and {w.shape}")
    ok = _usable_samples(t, q, w, valid)
    messages: list[str] = []
    speed = np.full(n, np.inf)
    accel = np.full(n, np.inf)
    for a, b in stretches(t, ok):
        dt = float(np.median(np.diff(t[a:b]))) if b - a > 1 else 0.0
        win = 2 * int(round(smooth / dt / 2)) + 1 if dt > 0 else 0
        if win < 5 or b - a < win:
            continue
        qd = savgol_filter(q[a:b], win, 2, deriv=1, delta=dt, axis=0, mode="interp")
        qdd = savgol_filter(q[a:b], win, 2, deriv=2, delta=dt, axis=0, mode="interp")
        speed[a:b] = np.max(np.abs(qd), axis=1)
        accel[a:b] = np.max(np.abs(qdd), axis=1)
    quiet = ok & (speed < max_speed) & (accel < max_accel)
    n_invalid = int(np.count_nonzero(~ok))
    n_moving = int(np.count_nonzero(ok & ~quiet))
    runs = _quiet_runs(t, quiet, settle, min_duration)
    kept = np.zeros(n, bool)
    for a, b in runs:
        kept[a:b] = True
    contact = np.zeros(n, bool)
    if contact_force is not None and np.any(kept):
        comp = compensate_gravity(robot, q[kept], w[kept], payload)[:, :3]
        dev = np.linalg.norm(comp - np.median(comp, axis=0), axis=1)
        bad = dev > contact_force
        if np.count_nonzero(bad) > 0.5 * bad.size:
            messages.append(
                f"nominal contact test skipped: it would reject {np.count_nonzero(bad)} of "
                f"{bad.size} quiet samples (nominal payload doubtful); robust refit only"
            )
        else:
            contact[np.flatnonzero(kept)[bad]] = True
    n_contact = int(np.count_nonzero(quiet & contact))
    mask = np.zeros(n, bool)
    ranges = []
    near_contact = dilate_mask(t, contact, settle)
    for a, b in _quiet_runs(t, kept & ~near_contact, 0.0, min_duration):
        mask[a:b] = True
        ranges.append((run, float(t[a]), float(t[b - 1])))
    n_selected = int(np.count_nonzero(mask))
    return SampleSelection(
        mask=mask,
        candidates=kept,
        contact=contact,
        run=np.full(n, run),
        n_total=n,
        n_invalid=n_invalid,
        n_moving=n_moving,
        n_contact=n_contact,
        n_edges=n - n_invalid - n_moving - n_contact - n_selected,
        n_selected=n_selected,
        ranges=tuple(ranges),
        max_speed=float(max_speed),
        max_accel=float(max_accel),
        contact_force=None if contact_force is None else float(contact_force),
        messages=tuple(messages),
    )


__all__ = ["SampleSelection", "select_quasi_static"]
