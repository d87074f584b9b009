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
:func:`surfid.wrench.compensate_gravity` takes as ``offset``; it is near zero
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
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_joints, as_wrench
from surfid.errors import CalibrationError
from surfid.filtering import dilate_mask, stretches
from surfid.robot.jacobian import skew
from surfid.robot.model import Payload, RobotModel
from surfid.session import ProbeLog
from surfid.units import DEG, MM
from surfid.wrench import WRENCH_LABELS, compensate_gravity, gravity_in_sensor

PAYLOAD_PARAMETERS = (
    "mass", "mc_x", "mc_y", "mc_z", "f0_x", "f0_y", "f0_z", "t0_x", "t0_y", "t0_z",
)
"""Unknowns of :func:`fit_payload`: [kg], [kg·m] (3), [N] (3), [N·m] (3)."""

MOUNT_PARAMETERS = tuple(f"A_{r}{c}" for r in "xyz" for c in "xyz") + ("f0_x", "f0_y", "f0_z")
"""Unknowns of :func:`fit_mount`: ``f = A g_S + f0``, A [kg] (row: force axis,
column: gravity axis in nominal S), f0 [N]."""


def _frozen(x, dtype=np.float64) -> NDArray:
    arr = np.array(x, dtype=dtype)
    arr.setflags(write=False)
    return arr


def _f(x: float) -> float | None:
    """JSON-ready float (None for NaN)."""
    x = float(x)
    return None if math.isnan(x) else x


def _fl(xs) -> list[float | None]:
    return [_f(x) for x in np.ravel(xs)]


# --------------------------------------------------------------------------
# sample selection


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
            object.__setattr__(self, name, _frozen(getattr(self, name), bool))
        object.__setattr__(self, "run", _frozen(self.run, np.int_))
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
    ok = np.isfinite(t) & np.isfinite(q).all(1) & np.isfinite(w).all(1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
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


# --------------------------------------------------------------------------
# linear least squares with an observability check


@dataclass(frozen=True, slots=True, kw_only=True)
class Resolution:
    """What "determined" means for the payload and mount fits.

    A parameter is **unobservable** if (a) its direction has a component
    larger than ``loading_tol`` in the numerical null space of the design
    matrix (singular values below ``rcond`` times the largest: the poses do
    not excite it at all), or (b) its standard error exceeds its resolution
    below (the poses excite it so little that the noise decides the number:
    it lies in the statistical near-null space). Either way no number is
    reported for it.

    Attributes
    ----------
    rcond : float
        Relative singular-value threshold of the numerical null space.
    loading_tol : float
        Largest tolerated component (0..1) of a parameter in that null space.
    mass : float
        [kg].
    cog : float
        Per COG component [m].
    force : float
        Force offsets [N].
    torque : float
        Torque offsets [N·m].
    mount_angle : float
        Mount rotation [rad] (the mount fit's matrix entries get
        ``mass * mount_angle``).
    """

    rcond: float = 1e-6
    loading_tol: float = 0.05
    mass: float = 0.05
    cog: float = 2e-3
    force: float = 0.5
    torque: float = 0.05
    mount_angle: float = 0.5 * DEG

    def to_dict(self) -> dict:
        """JSON-ready dict (SI)."""
        return {"rcond": self.rcond, "loading_tol": self.loading_tol, "mass_kg": self.mass,
                "cog_m": self.cog, "force_N": self.force, "torque_Nm": self.torque,
                "mount_angle_rad": self.mount_angle}


@dataclass(frozen=True, slots=True, kw_only=True)
class Unobservable:
    """A parameter the data cannot determine.

    Attributes
    ----------
    parameter : str
        Name, e.g. ``"mc_z"`` (one of the fit's unknowns) or ``"cog_z"``.
    loading : float
        Norm of its component in the numerical null space (0..1; 0 when it
        is only too poorly determined).
    reason : str
        Why, in words (what the poses failed to excite).
    confounded_with : tuple of str
        Unknowns sharing a (near-)null direction with it (empty: never
        excited at all).
    std_error : float
        Its standard error where finite (poorly determined), else NaN.
    """

    parameter: str
    loading: float
    reason: str
    confounded_with: tuple[str, ...] = ()
    std_error: float = math.nan

    def __post_init__(self) -> None:
        object.__setattr__(self, "confounded_with", tuple(self.confounded_with))

    def to_dict(self) -> dict:
        """JSON-ready dict."""
        return {"parameter": self.parameter, "loading": self.loading, "reason": self.reason,
                "confounded_with": list(self.confounded_with), "std_error": _f(self.std_error)}


@dataclass(frozen=True, slots=True)
class _Solution:
    values: NDArray[np.float64]  # minimum-norm solution within the numerical rank
    cov: NDArray[np.float64]  # its covariance (NaN-free; null directions excluded)
    structural: NDArray[np.bool_]  # not in the numerical null space
    loadings: NDArray[np.float64]
    singular_values: NDArray[np.float64]  # of the unit-column-scaled design (for cond)
    near_null: NDArray[np.float64]  # (p, k) directions with std above the resolution
    rank: int
    residuals: NDArray[np.float64]


def _observable_lstsq(a, b, resolution_units, rcond: float, loading_tol: float) -> _Solution:
    """Truncated-SVD least squares of noise-weighted rows ``a x = b``.

    The columns are expressed in units of each parameter's resolution, so a
    singular value below 1 means a direction the data determine worse than
    the resolution (near-null), and one below ``rcond`` times the largest a
    direction they do not determine at all (null).
    """
    tol = np.asarray(resolution_units, dtype=np.float64)
    a_t = a * tol
    # singular values and right singular vectors from the small Gram matrix
    # (p x p), so no (rows x p) factor is formed for long logs
    ev, v = np.linalg.eigh(a_t.T @ a_t)
    order = np.argsort(ev)[::-1]
    s = np.sqrt(np.clip(ev[order], 0.0, None))
    vt = v[:, order].T
    keep = s > (rcond * s[0] if s.size and s[0] > 0 else np.inf)
    rank = int(np.count_nonzero(keep))
    v_r, v_0 = vt[keep].T, vt[~keep].T
    inv_s2 = 1.0 / s[keep] ** 2
    x = tol * (v_r @ (inv_s2 * (v_r.T @ (a_t.T @ b))))
    res = b - a @ x
    sigma2 = float(res @ res) / max(a.shape[0] - rank, 1)
    cov = sigma2 * ((v_r * inv_s2) @ v_r.T) * np.outer(tol, tol)
    loadings = np.linalg.norm(v_0, axis=1) if v_0.size else np.zeros(a.shape[1])
    weak = ~keep | (np.sqrt(sigma2) / np.where(s > 0, s, np.inf) > 1.0) | (s == 0)
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    s_unit = np.sqrt(np.clip(np.linalg.eigvalsh((a / scale).T @ (a / scale)), 0.0, None))[::-1]
    return _Solution(
        values=x, cov=cov, structural=loadings <= loading_tol, loadings=loadings,
        singular_values=s_unit, near_null=vt[weak].T, rank=rank, residuals=res,
    )


def _lag1_inflation(res: NDArray[np.float64], groups: Sequence[tuple[int, int]]) -> float:
    """sqrt((1 + rho) / (1 - rho)) from the lag-1 autocorrelation of residuals (n, k).

    Corrects standard errors for serially correlated samples (AR(1)
    approximation), computed within stretches; never below 1.
    """
    num = np.zeros(res.shape[1])
    den = np.zeros(res.shape[1])
    for a, b in groups:
        r = res[a:b] - res[a:b].mean(axis=0)
        if b - a > 2:
            num += np.sum(r[1:] * r[:-1], axis=0)
            den += np.sum(r * r, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
    rho = float(np.clip(np.max(rho), 0.0, 0.98))
    return math.sqrt((1 + rho) / (1 - rho))


def _unit(g_sensor: NDArray[np.float64]) -> NDArray[np.float64]:
    return g_sensor / np.linalg.norm(g_sensor, axis=1, keepdims=True)


def _gravity_spread(g_sensor: NDArray[np.float64]):
    """RMS spread of the gravity directions along their principal axes (3,), and the axes."""
    u = _unit(g_sensor)
    _, sv, vt = np.linalg.svd(u - u.mean(axis=0), full_matrices=False)
    spread = np.zeros(3)
    spread[: sv.size] = sv / math.sqrt(len(u))
    return spread, vt


def _sparse_basis(directions: NDArray[np.float64]) -> NDArray[np.float64]:
    """A canonical basis (k, p) of the span of ``directions`` (p, k): reduced row echelon.

    An eigen-solver returns an arbitrary basis of a degenerate null space;
    the echelon form pairs each pivot parameter with the few it trades off
    against, which is what the explanation needs.
    """
    m = np.array(np.asarray(directions).T, dtype=np.float64)
    rows, cols = m.shape
    r = 0
    for c in range(cols):
        if r == rows:
            break
        piv = r + int(np.argmax(np.abs(m[r:, c])))
        if abs(m[piv, c]) < 1e-6:
            continue
        m[[r, piv]] = m[[piv, r]]
        m[r] /= m[r, c]
        for i in range(rows):
            if i != r:
                m[i] -= m[i, c] * m[r]
        r += 1
    m[np.abs(m) < 1e-9] = 0.0
    return m[:r]


def _null_combinations(directions, names, tol: float = 0.05) -> tuple[dict[str, float], ...]:
    out = []
    for v in _sparse_basis(directions):
        v = v / np.max(np.abs(v))
        out.append({n: round(float(c), 3) for n, c in zip(names, v, strict=True) if abs(c) > tol})
    return tuple(out)


def _direction_text(v: NDArray[np.float64]) -> str:
    return "(" + ", ".join(f"{x + 0.0:+.2f}" for x in v) + ")"


def _structural_reason(g_sensor, kind: str) -> str:
    """Why the poses leave a parameter unexcited, from the gravity directions seen."""
    u = _unit(g_sensor)
    spread, vt = _gravity_spread(g_sensor)
    dim = int(np.count_nonzero(spread > 1e-3))
    if dim == 0:
        return (
            f"gravity had a single direction in S {_direction_text(u[0])} in all selected "
            "samples (poses differ only by a rotation about the gravity direction, e.g. "
            "wrist yaw with the tool vertical)"
        )
    if dim == 1:
        return (
            "gravity took only two directions in S; the COG along their difference "
            f"{_direction_text(vt[0])} is confounded with the torque offset"
        )
    if dim == 2 and kind == "mount":
        normal = np.cross(vt[0], vt[1])
        if abs(float(u.mean(axis=0) @ normal)) < 1e-2:
            return (
                "the gravity directions in S lie on one plane through the origin (e.g. a "
                "sweep of one joint), so gravity never acted along its normal "
                f"{_direction_text(normal)} in S"
            )
        return (
            "the gravity directions in S lie on one cone (a rotation about a fixed axis "
            f"{_direction_text(normal)} in S), so the response along that axis is "
            "confounded with the force offset"
        )
    return "the poses do not excite it (null space of the design matrix)"


def _weak_reason(g_sensor, std: float, tol: float, unit: str, scale: float) -> str:
    u = _unit(g_sensor)
    mean = u.mean(axis=0)
    mean /= np.linalg.norm(mean) if np.linalg.norm(mean) > 0 else 1.0
    half = math.degrees(float(np.max(np.arccos(np.clip(u @ mean, -1.0, 1.0)))))
    return (
        f"standard error {std / scale:.3g} {unit} exceeds the resolution {tol / scale:.3g} "
        f"{unit}: the poses barely excite it (gravity directions in S stay within "
        f"{half:.1f}° of their mean)"
    )


def _partners(name: str, names, combos) -> tuple[str, ...]:
    return tuple(p for p in names if p != name and any(name in c and p in c for c in combos))


def _payload_design(g_sensor: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows (n, 6, 10) of ``[f; tau] = A [m, mc, f0, tau0]``."""
    n = g_sensor.shape[0]
    a = np.zeros((n, 6, 10))
    a[:, :3, 0] = g_sensor
    a[:, :3, 4:7] = np.eye(3)
    a[:, 3:, 1:4] = -skew(g_sensor)  # (m c) x g = -[g]x (m c)
    a[:, 3:, 7:10] = np.eye(3)
    return a


@dataclass(frozen=True, slots=True, kw_only=True)
class PayloadFit:
    """Result of :func:`fit_payload`.

    Attributes
    ----------
    values : ndarray, shape (10,)
        Estimates of :data:`PAYLOAD_PARAMETERS` [kg, kg·m, N, N·m]; NaN where
        unobservable.
    std_errors : ndarray, shape (10,)
        Standard errors; NaN in the numerical null space, finite (and above
        the resolution) for parameters that are merely too poorly determined.
    observable : ndarray of bool, shape (10,)
    loadings : ndarray, shape (10,)
        Component of each parameter's direction in the numerical null space.
    cog, cog_std : ndarray, shape (3,)
        Centre of gravity in S and its standard error [m] (first-order
        propagation of ``m c`` and ``m``); ``cog`` NaN where unobservable.
    cog_observable : ndarray of bool, shape (3,)
    singular_values : ndarray, shape (10,)
        Of the unit-column-scaled, noise-weighted design matrix, descending.
    rank : int
        Numerical rank (singular values above ``resolution.rcond``).
    condition_number : float
        Largest over smallest of ``singular_values`` (inf if one is zero).
    n_samples : int
    residual_rms : ndarray, shape (6,)
        Per channel [N, N·m].
    channel_sigma : ndarray, shape (6,)
        Noise level used to weight each channel [N, N·m].
    std_inflation : float
        Factor applied to the standard errors for serially correlated
        residuals (1 for white noise).
    gravity : float
        [m/s²].
    gravity_spread : ndarray, shape (3,)
        RMS spread of the gravity directions in S along their principal axes
        (0 along axes the poses did not explore).
    unobservable : tuple of Unobservable
        One entry per unobservable unknown, and ``cog_x``... for COG
        components that are undetermined while ``m c`` is not.
    null_combinations : tuple of dict
        Each (near-)null direction as ``{parameter: coefficient}``.
    reset_wrench : ndarray, shape (6,)
        Reset wrench [N, N·m] implied by the fitted payload (NaN where not
        determined).
    resolution : Resolution
    solution : ndarray, shape (10,)
        The minimum-norm least-squares solution, unobservable components
        included (arbitrary; only for predicting the data, as
        :func:`payload_residuals` does).
    """

    values: NDArray[np.float64]
    std_errors: NDArray[np.float64]
    observable: NDArray[np.bool_]
    loadings: NDArray[np.float64]
    cog: NDArray[np.float64]
    cog_std: NDArray[np.float64]
    cog_observable: NDArray[np.bool_]
    singular_values: NDArray[np.float64]
    rank: int
    condition_number: float
    n_samples: int
    residual_rms: NDArray[np.float64]
    channel_sigma: NDArray[np.float64]
    std_inflation: float
    gravity: float
    gravity_spread: NDArray[np.float64]
    unobservable: tuple[Unobservable, ...]
    null_combinations: tuple[dict[str, float], ...]
    reset_wrench: NDArray[np.float64]
    resolution: Resolution = field(default_factory=Resolution)
    solution: NDArray[np.float64] = field(repr=False)

    def __post_init__(self) -> None:
        for name in ("values", "std_errors", "loadings", "cog", "cog_std", "singular_values",
                     "residual_rms", "channel_sigma", "gravity_spread", "reset_wrench",
                     "solution"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        for name in ("observable", "cog_observable"):
            object.__setattr__(self, name, _frozen(getattr(self, name), bool))
        object.__setattr__(self, "unobservable", tuple(self.unobservable))
        object.__setattr__(self, "null_combinations", tuple(self.null_combinations))

    @property
    def mass(self) -> float:
        """Mass [kg] (NaN if unobservable)."""
        return float(self.values[0])

    @property
    def mass_std(self) -> float:
        """Standard error of the mass [kg]."""
        return float(self.std_errors[0])

    @property
    def force_offset(self) -> NDArray[np.float64]:
        """Fitted ``f0`` [N] (includes minus the reset force), shape (3,)."""
        return self.values[4:7].copy()

    @property
    def torque_offset(self) -> NDArray[np.float64]:
        """Fitted ``tau0`` [N·m] (includes minus the reset torque), shape (3,)."""
        return self.values[7:10].copy()

    @property
    def bias(self) -> NDArray[np.float64]:
        """Sensor bias beyond the reset convention, ``[f0; tau0] + reset wrench``, (6,).

        The ``offset`` to give :func:`surfid.wrench.compensate_gravity`
        together with :meth:`payload`.
        """
        return self.values[4:10] + self.reset_wrench

    @property
    def fully_observable(self) -> bool:
        """Mass and all COG components are determined."""
        return bool(self.observable[0] and np.all(self.cog_observable))

    def unobservable_names(self) -> tuple[str, ...]:
        """Names of the unobservable quantities in user terms (mass, cog_x, ..., f0_x, ...)."""
        out = [] if self.observable[0] else ["mass"]
        out += [f"cog_{a}" for a, ok in zip("xyz", self.cog_observable, strict=True) if not ok]
        out += [n for n, ok in zip(PAYLOAD_PARAMETERS[4:], self.observable[4:], strict=True)
                if not ok]
        return tuple(out)

    def payload(self) -> Payload:
        """The identified :class:`~surfid.robot.model.Payload`.

        Raises
        ------
        CalibrationError
            If the mass or a COG component is unobservable.
        """
        if not self.fully_observable:
            missing = ", ".join(n for n in self.unobservable_names() if n[:2] not in ("f0", "t0"))
            raise CalibrationError(
                f"payload not determined by these poses: {missing} unobservable "
                "(record more orientations of gravity in S; see docs/wrench.md)"
            )
        return Payload(mass=self.mass, cog=self.cog, gravity=self.gravity)

    def to_dict(self) -> dict:
        """JSON-ready dict in SI units (NaN as null)."""
        return {
            "mass_kg": _f(self.mass),
            "mass_std_kg": _f(self.mass_std),
            "cog_m": _fl(self.cog),
            "cog_std_m": _fl(self.cog_std),
            "force_offset_N": _fl(self.force_offset),
            "torque_offset_Nm": _fl(self.torque_offset),
            "bias": _fl(self.bias),
            "parameters": {
                n: {"value": _f(v), "std": _f(s), "observable": bool(o), "loading": float(ld)}
                for n, v, s, o, ld in zip(PAYLOAD_PARAMETERS, self.values, self.std_errors,
                                          self.observable, self.loadings, strict=True)
            },
            "rank": self.rank,
            "condition_number": _f(self.condition_number) if math.isfinite(
                self.condition_number) else None,
            "singular_values": _fl(self.singular_values),
            "n_samples": self.n_samples,
            "residual_rms": dict(zip(WRENCH_LABELS, _fl(self.residual_rms), strict=True)),
            "channel_sigma": dict(zip(WRENCH_LABELS, _fl(self.channel_sigma), strict=True)),
            "std_inflation": self.std_inflation,
            "gravity_m_s2": self.gravity,
            "gravity_spread": _fl(self.gravity_spread),
            "unobservable": [u.to_dict() for u in self.unobservable],
            "unobservable_names": list(self.unobservable_names()),
            "null_combinations": [dict(c) for c in self.null_combinations],
            "resolution": self.resolution.to_dict(),
        }

    def to_toml(self, source: str = "") -> str:
        """A ``[payload]`` section for a robot description file.

        Raises
        ------
        CalibrationError
            If the payload is not fully observable (nothing is written).
        """
        p = self.payload()
        cog_mm = ", ".join(f"{x / MM:.2f}" for x in p.cog)
        std_mm = ", ".join(f"{x / MM:.2g}" for x in self.cog_std)
        lines = [
            "# Payload identified by `surfid calibrate payload`"
            + (f" from {source}" if source else ""),
            f"# mass +- {self.mass_std:.2g} kg, cog +- [{std_mm}] mm (1 sigma); "
            f"{self.n_samples} samples, rank {self.rank}, condition {self.condition_number:.3g}",
            "[payload]",
            f"mass_kg = {p.mass:.4f}",
            f"cog_mm = [{cog_mm}]  # in frame S",
            f"gravity_m_s2 = {p.gravity:g}",
            "",
        ]
        return "\n".join(lines)


def fit_payload(
    robot: RobotModel,
    q: ArrayLike,
    wrench_s: ArrayLike,
    *,
    gravity: float | None = None,
    channel_sigma: ArrayLike | None = None,
    groups: Sequence[tuple[int, int]] | None = None,
    resolution: Resolution | None = None,
) -> PayloadFit:
    """Least-squares payload fit on free-air samples (see the module docstring).

    Parameters
    ----------
    robot : RobotModel
        Kinematics (for ``g_S``), the reset pose, and the nominal mass (which
        sets the scale of the ``m c`` resolution).
    q : array-like, shape (n, 6)
        Joint angles [rad] of quasi-static free-air samples.
    wrench_s : array-like, shape (n, 6)
        Measured wrench in S, reset-zeroed [N, N·m].
    gravity : float, optional
        [m/s²]; default ``robot.payload.gravity``.
    channel_sigma : array-like, shape (6,), optional
        Noise of each channel [N, N·m] to weight the rows; default: from the
        residuals of an unweighted first pass.
    groups : sequence of (int, int), optional
        Contiguous stretches (index ranges) for the serial-correlation
        correction of the standard errors; default one stretch.
    resolution : Resolution, optional
        When a parameter counts as determined (defaults of
        :class:`Resolution`).

    Returns
    -------
    PayloadFit

    Raises
    ------
    CalibrationError
        With fewer than 3 samples.

    Examples
    --------
    Two poses only (tool horizontal, then down): the mass is determined, the
    COG is not, and no number is given for it:

    >>> from surfid.robot import load_robot
    >>> from surfid.wrench import gravity_wrench, reset_wrench
    >>> robot = load_robot("irb2000")
    >>> q = np.zeros((4, 6)); q[2:, 4] = np.pi / 2
    >>> fit = fit_payload(robot, q, gravity_wrench(robot, q) - reset_wrench(robot),
    ...                   channel_sigma=[0.5, 0.5, 0.5, 0.02, 0.02, 0.02])
    >>> round(fit.mass, 6), fit.cog.tolist()
    (7.0, [nan, nan, nan])
    """
    res_cfg = resolution or Resolution()
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    if q.ndim != 2 or w.shape != q.shape:
        raise ValueError(f"q, wrench_s: expected matching shapes (n, 6), got {q.shape}, {w.shape}")
    n = q.shape[0]
    if n < 3:
        raise CalibrationError(f"payload fit needs at least 3 free-air samples, got {n}")
    g = robot.payload.gravity if gravity is None else float(gravity)
    g_s = gravity_in_sensor(robot, q, g)
    a = _payload_design(g_s)
    m_ref = robot.payload.mass if robot.payload.mass > 0 else 1.0
    units = np.r_[res_cfg.mass, [m_ref * res_cfg.cog] * 3, [res_cfg.force] * 3,
                  [res_cfg.torque] * 3]
    if channel_sigma is None:
        first = _observable_lstsq(a.reshape(-1, 10), w.reshape(-1), units, res_cfg.rcond,
                                  res_cfg.loading_tol)
        sig = np.sqrt(np.mean(first.residuals.reshape(n, 6) ** 2, axis=0))
    else:
        sig = np.asarray(channel_sigma, dtype=np.float64)
    sig = np.maximum(np.nan_to_num(sig, nan=1.0), np.array([1e-3] * 3 + [1e-5] * 3))
    sol = _observable_lstsq((a / sig[None, :, None]).reshape(-1, 10), (w / sig).reshape(-1),
                            units, res_cfg.rcond, res_cfg.loading_tol)
    resid = sol.residuals.reshape(n, 6) * sig
    infl = _lag1_inflation(resid, groups or [(0, n)])
    x = sol.values
    cov = sol.cov * infl**2
    std = np.where(sol.structural, np.sqrt(np.clip(np.diag(cov), 0, None)), np.nan)
    observable = sol.structural & (std <= units)
    # COG = (m c) / m, first-order error propagation
    with np.errstate(divide="ignore", invalid="ignore"):
        cog = x[1:4] / x[0]
        jac = np.zeros((3, 4))
        jac[:, 0] = -x[1:4] / x[0] ** 2
        jac[:, 1:] = np.eye(3) / x[0]
        cog_std = np.sqrt(np.clip(np.diag(jac @ cov[:4, :4] @ jac.T), 0, None))
    cog_std = np.where(sol.structural[0] & sol.structural[1:4], cog_std, np.nan)
    cog_ok = observable[0] & observable[1:4] & (cog_std <= res_cfg.cog)
    values = np.where(observable, x, np.nan)
    # explanations
    combos = _null_combinations(sol.near_null, PAYLOAD_PARAMETERS)
    structural_why = _structural_reason(g_s, "payload")
    unit_of = ["kg"] + ["kg*mm"] * 3 + ["N"] * 3 + ["N*m"] * 3
    scale_of = [1.0] + [MM] * 3 + [1.0] * 6
    unobs = []
    for j, name in enumerate(PAYLOAD_PARAMETERS):
        if observable[j]:
            continue
        if not sol.structural[j]:
            why = structural_why
        elif 1 <= j <= 3 and np.isfinite(cog_std[j - 1]):
            why = "COG " + _weak_reason(g_s, cog_std[j - 1], res_cfg.cog, "mm", MM)
        else:
            why = _weak_reason(g_s, std[j], units[j], unit_of[j], scale_of[j])
        unobs.append(Unobservable(parameter=name, loading=float(sol.loadings[j]), reason=why,
                                  confounded_with=_partners(name, PAYLOAD_PARAMETERS, combos),
                                  std_error=float(std[j])))
    for k, axis in enumerate("xyz"):
        if not cog_ok[k] and observable[0] and observable[1 + k]:
            unobs.append(Unobservable(
                parameter=f"cog_{axis}", loading=0.0,
                reason=_weak_reason(g_s, cog_std[k], res_cfg.cog, "mm", MM),
                std_error=float(cog_std[k])))
    s = sol.singular_values
    g_reset = gravity_in_sensor(robot, robot.sensor.reset_joints, g)
    reset = np.concatenate([values[0] * g_reset, np.cross(values[1:4], g_reset)])
    return PayloadFit(
        values=values, std_errors=std, observable=observable, loadings=sol.loadings,
        cog=np.where(cog_ok, cog, np.nan), cog_std=cog_std, cog_observable=cog_ok,
        singular_values=s, rank=sol.rank,
        condition_number=float(s[0] / s[-1]) if s[-1] > 0 else math.inf, n_samples=n,
        residual_rms=np.sqrt(np.mean(resid**2, axis=0)), channel_sigma=sig,
        std_inflation=infl, gravity=g, gravity_spread=_gravity_spread(g_s)[0],
        unobservable=tuple(unobs), null_combinations=combos, reset_wrench=reset,
        resolution=res_cfg, solution=x,
    )


def payload_residuals(robot: RobotModel, fit: PayloadFit, q: ArrayLike,
                      wrench_s: ArrayLike) -> NDArray[np.float64]:
    """Measured minus modelled wrench (n, 6) [N, N·m], with the full LSQ solution."""
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    g_s = gravity_in_sensor(robot, q, fit.gravity)
    return w - _payload_design(g_s) @ fit.solution


# --------------------------------------------------------------------------
# the thesis' method (section 3.4, eqs. 5-6)


@dataclass(frozen=True, slots=True, kw_only=True)
class ThesisPayloadEstimate:
    """The thesis' mass and lever from per-pose readings (section 3.4).

    ``alpha`` is the elevation of gravity above the xy plane of S
    (``sin alpha = g_S,z / g``); on the thesis' q5 sweep it equals q5. Per pose
    eq. 5 gives ``m = sqrt(fx² + fy²) / (g cos alpha)`` (used where
    ``cos alpha > 0.3``), eq. 6 gives ``m = fz / (g (sin alpha - 1))`` (the
    reset added back; used where ``1 - sin alpha > 0.3``); the mass is the
    mean of all of them, as in the thesis. The lever along z_S is
    ``(my fx - mx fy) / (fx² + fy²)`` (torque divided by force, both ratios
    combined), averaged over poses with a lateral force above 0.3 m g.

    Attributes
    ----------
    mass, mass_eq5, mass_eq6, mass_std : float
        [kg]; ``mass_std`` is the standard error of the mean.
    lever, lever_std : float
        [m].
    n_poses : int
    alpha : ndarray, shape (k,)
        [rad] per pose.
    mass_per_pose_eq5, mass_per_pose_eq6, lever_per_pose : ndarray, shape (k,)
        NaN where the equation was not used.
    """

    mass: float
    mass_eq5: float
    mass_eq6: float
    mass_std: float
    lever: float
    lever_std: float
    n_poses: int
    alpha: NDArray[np.float64]
    mass_per_pose_eq5: NDArray[np.float64]
    mass_per_pose_eq6: NDArray[np.float64]
    lever_per_pose: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("alpha", "mass_per_pose_eq5", "mass_per_pose_eq6", "lever_per_pose"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))

    def to_dict(self) -> dict:
        """JSON-ready dict (SI)."""
        return {
            "mass_kg": _f(self.mass),
            "mass_eq5_kg": _f(self.mass_eq5),
            "mass_eq6_kg": _f(self.mass_eq6),
            "mass_std_kg": _f(self.mass_std),
            "lever_m": _f(self.lever),
            "lever_std_m": _f(self.lever_std),
            "n_poses": self.n_poses,
            "alpha_rad": _fl(self.alpha),
        }


def _mean_sem(x: NDArray[np.float64]) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    sem = float(np.std(x, ddof=1) / math.sqrt(x.size)) if x.size > 1 else math.nan
    return float(np.mean(x)), sem


def thesis_payload(
    robot: RobotModel, q: ArrayLike, wrench_s: ArrayLike, gravity: float | None = None
) -> ThesisPayloadEstimate:
    """The thesis' eqs. 5-6 and torque/force lever, on one reading per pose.

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (k, 6)
        Joint angles [rad] of the poses.
    wrench_s : array-like, shape (k, 6)
        Reset-zeroed readings in S [N, N·m] (e.g. per-pose medians).
    gravity : float, optional
        [m/s²]; default ``robot.payload.gravity``.

    Returns
    -------
    ThesisPayloadEstimate

    References
    ----------
    Thesis, section 3.4, equations 5 and 6.
    """
    q = np.atleast_2d(as_joints(q))
    w = np.atleast_2d(as_wrench(wrench_s, "wrench_s"))
    g = robot.payload.gravity if gravity is None else float(gravity)
    g_s = gravity_in_sensor(robot, q, g)
    sin_a = np.clip(g_s[:, 2] / g, -1.0, 1.0)
    alpha = np.arcsin(sin_a)
    cos_a = np.cos(alpha)
    lateral = np.hypot(w[:, 0], w[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        m5 = np.where(cos_a > 0.3, lateral / (g * cos_a), np.nan)
        m6 = np.where(1 - sin_a > 0.3, w[:, 2] / (g * (sin_a - 1)), np.nan)
    both = np.concatenate([m5, m6])
    mass, mass_std = _mean_sem(both)
    ok = lateral > 0.3 * (mass if math.isfinite(mass) else np.inf) * g
    with np.errstate(divide="ignore", invalid="ignore"):
        lever = np.where(ok, (w[:, 4] * w[:, 0] - w[:, 3] * w[:, 1]) / lateral**2, np.nan)
    lev, lev_std = _mean_sem(lever)
    return ThesisPayloadEstimate(
        mass=mass, mass_eq5=_mean_sem(m5)[0], mass_eq6=_mean_sem(m6)[0], mass_std=mass_std,
        lever=lev, lever_std=lev_std, n_poses=int(q.shape[0]), alpha=alpha,
        mass_per_pose_eq5=m5, mass_per_pose_eq6=m6, lever_per_pose=lever,
    )


# --------------------------------------------------------------------------
# sensor-mount misalignment


@dataclass(frozen=True, slots=True, kw_only=True)
class MountFit:
    """Small rotation of the sensor mount from a 12-unknown force fit.

    ``f = A g_S + f0`` with ``g_S`` from the nominal kinematics; if the true
    sensor frame is the nominal one rotated by ``E``, ``A = m E^T``. ``E`` is
    the rotation nearest to ``A^T / m`` (SVD projection onto SO(3)).

    Attributes
    ----------
    values, std_errors : ndarray, shape (12,)
        :data:`MOUNT_PARAMETERS`; NaN where unobservable.
    observable : ndarray of bool, shape (12,)
    rank : int
    condition_number : float
    rotation : ndarray, shape (3, 3)
        ``E``: pose of the true S in the nominal S (NaN if not determined).
    rotation_vector : ndarray, shape (3,)
        Axis times angle [rad] of ``E``, in nominal S.
    rotation_vector_std : ndarray, shape (3,)
        Its standard errors [rad] (small-angle approximation).
    angle : float
        Misalignment angle [rad].
    mass : float
        Mean singular value of A [kg].
    unobservable : tuple of Unobservable
    residual_rms : ndarray, shape (3,)
        [N].
    """

    values: NDArray[np.float64]
    std_errors: NDArray[np.float64]
    observable: NDArray[np.bool_]
    rank: int
    condition_number: float
    rotation: NDArray[np.float64]
    rotation_vector: NDArray[np.float64]
    rotation_vector_std: NDArray[np.float64]
    angle: float
    mass: float
    unobservable: tuple[Unobservable, ...]
    residual_rms: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("values", "std_errors", "rotation", "rotation_vector",
                     "rotation_vector_std", "residual_rms"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        object.__setattr__(self, "observable", _frozen(self.observable, bool))

    @property
    def determined(self) -> bool:
        """All twelve unknowns are observable."""
        return bool(np.all(self.observable))

    def to_dict(self) -> dict:
        """JSON-ready dict (SI, radians)."""
        return {
            "determined": self.determined,
            "rank": self.rank,
            "condition_number": _f(self.condition_number) if math.isfinite(
                self.condition_number) else None,
            "angle_rad": _f(self.angle),
            "rotation_vector_rad": _fl(self.rotation_vector),
            "rotation_vector_std_rad": _fl(self.rotation_vector_std),
            "rotation": [_fl(r) for r in self.rotation],
            "mass_kg": _f(self.mass),
            "parameters": {
                n: {"value": _f(v), "std": _f(s), "observable": bool(o)}
                for n, v, s, o in zip(MOUNT_PARAMETERS, self.values, self.std_errors,
                                      self.observable, strict=True)
            },
            "residual_rms_N": _fl(self.residual_rms),
            "unobservable": [u.to_dict() for u in self.unobservable],
        }


def fit_mount(
    robot: RobotModel,
    q: ArrayLike,
    wrench_s: ArrayLike,
    *,
    gravity: float | None = None,
    resolution: Resolution | None = None,
) -> MountFit:
    """Estimate a small rotation of the sensor mount from free-air forces.

    Needs gravity directions in S that are not on one plane or cone (not only
    one joint swept): otherwise the response along the missing direction is
    unobservable and the rotation is refused (NaN, with the reason).

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (n, 6)
        Joint angles [rad] of free-air samples.
    wrench_s : array-like, shape (n, 6)
        Reset-zeroed readings in S [N, N·m] (only the forces are used).
    gravity : float, optional
        [m/s²].
    resolution : Resolution, optional
        As in :func:`fit_payload` (``mount_angle`` and ``force`` apply).

    Returns
    -------
    MountFit
    """
    from scipy.spatial.transform import Rotation

    res_cfg = resolution or Resolution()
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    n = q.shape[0]
    if n < 4:
        raise CalibrationError(f"mount fit needs at least 4 free-air samples, got {n}")
    g = robot.payload.gravity if gravity is None else float(gravity)
    g_s = gravity_in_sensor(robot, q, g)
    a = np.zeros((n, 3, 12))
    for i in range(3):
        a[:, i, 3 * i : 3 * i + 3] = g_s
        a[:, i, 9 + i] = 1.0
    m_ref = robot.payload.mass if robot.payload.mass > 0 else 1.0
    units = np.r_[[m_ref * res_cfg.mount_angle] * 9, [res_cfg.force] * 3]
    f = w[:, :3]
    first = _observable_lstsq(a.reshape(-1, 12), f.reshape(-1), units, res_cfg.rcond,
                              res_cfg.loading_tol)
    sig = np.maximum(np.sqrt(np.mean(first.residuals.reshape(n, 3) ** 2, axis=0)), 1e-3)
    sol = _observable_lstsq((a / sig[None, :, None]).reshape(-1, 12), (f / sig).reshape(-1),
                            units, res_cfg.rcond, res_cfg.loading_tol)
    std = np.where(sol.structural, np.sqrt(np.clip(np.diag(sol.cov), 0, None)), np.nan)
    observable = sol.structural & (std <= units)
    values = np.where(observable, sol.values, np.nan)
    s = sol.singular_values
    combos = _null_combinations(sol.near_null, MOUNT_PARAMETERS)
    structural_why = _structural_reason(g_s, "mount")
    unobs = tuple(
        Unobservable(
            parameter=name, loading=float(sol.loadings[j]),
            reason=structural_why if not sol.structural[j] else _weak_reason(
                g_s, std[j], units[j], "kg" if j < 9 else "N", 1.0),
            confounded_with=_partners(name, MOUNT_PARAMETERS, combos),
            std_error=float(std[j]),
        )
        for j, name in enumerate(MOUNT_PARAMETERS) if not observable[j]
    )
    rot = np.full((3, 3), np.nan)
    rotvec = np.full(3, np.nan)
    rotvec_std = np.full(3, np.nan)
    angle = mass = math.nan
    if np.all(observable):
        mat = values[:9].reshape(3, 3)
        u, sv, vt = np.linalg.svd(mat)
        d = np.sign(np.linalg.det(u @ vt))
        et = u @ np.diag([1.0, 1.0, d]) @ vt  # nearest rotation to A / m = E^T
        rot = et.T
        mass = float(np.mean(sv))
        rotvec = Rotation.from_matrix(rot).as_rotvec()
        angle = float(np.linalg.norm(rotvec))
        # small angles: A = m (I - [theta]x), theta_x = (A_yz - A_zy) / 2m, ...
        sa = std[:9].reshape(3, 3)
        rotvec_std = np.array([math.hypot(sa[1, 2], sa[2, 1]), math.hypot(sa[2, 0], sa[0, 2]),
                               math.hypot(sa[0, 1], sa[1, 0])]) / (2 * mass)
    return MountFit(
        values=values, std_errors=std, observable=observable, rank=sol.rank,
        condition_number=float(s[0] / s[-1]) if s[-1] > 0 else math.inf, rotation=rot,
        rotation_vector=rotvec, rotation_vector_std=rotvec_std, angle=angle, mass=mass,
        unobservable=unobs,
        residual_rms=np.sqrt(np.mean((sol.residuals.reshape(n, 3) * sig) ** 2, axis=0)),
    )


# --------------------------------------------------------------------------
# whole procedure on logs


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
        object.__setattr__(self, "noise", _frozen(self.noise))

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
            "noise": dict(zip(WRENCH_LABELS, _fl(self.noise), strict=True)),
            "residual_to_noise": dict(zip(WRENCH_LABELS, _fl(self.residual_to_noise),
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
    """
    runs = [logs] if isinstance(logs, ProbeLog) else list(logs)
    if not runs:
        raise CalibrationError("no runs given")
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
    if np.count_nonzero(keep) < 20:
        raise CalibrationError(
            f"only {np.count_nonzero(keep)} quasi-static free-air samples among {total} "
            f"({sum(s.n_moving for s in sels)} moving, {sum(s.n_contact for s in sels)} "
            f"in contact, {sum(s.n_invalid for s in sels)} invalid); need at least 20: "
            "record a few seconds at rest in several orientations"
        )
    # candidate stretches (contiguous in their run) within the concatenation
    starts = np.flatnonzero(np.r_[True, np.diff(pos) > 1])
    ends = np.r_[starts[1:], n]
    noise = _noise_from_stretches(w, _groups_of(np.flatnonzero(keep), starts, ends), keep)
    sigma = None if not np.all(np.isfinite(noise)) else noise
    for _ in range(max(int(max_iter), 1)):
        fit = fit_payload(robot, q[keep], w[keep], channel_sigma=sigma,
                          groups=_groups_of(np.flatnonzero(keep), starts, ends),
                          resolution=resolution)
        res = payload_residuals(robot, fit, q, w)
        centre = np.median(res[keep], axis=0)
        rob = 1.4826 * np.median(np.abs(res[keep] - centre), axis=0)
        rob = np.maximum(rob, np.array([1e-3] * 3 + [1e-5] * 3))
        new_keep = np.all(np.abs(res - centre) <= outlier_sigma * rob, axis=1)
        if np.array_equal(new_keep, keep) or np.count_nonzero(new_keep) < 20:
            break
        keep = new_keep
    else:  # iterations used up: fit the last sample set
        fit = fit_payload(robot, q[keep], w[keep], channel_sigma=sigma,
                          groups=_groups_of(np.flatnonzero(keep), starts, ends),
                          resolution=resolution)
    # per-stretch medians for the thesis' method
    groups = _groups_of(np.flatnonzero(keep), starts, ends)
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
    n_inv = sum(s.n_invalid for s in sels)
    n_mov = sum(s.n_moving for s in sels)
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


def _groups_of(idx, starts, ends) -> list[tuple[int, int]]:
    """Stretches (over the compressed index ``idx``) of the original stretches."""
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
