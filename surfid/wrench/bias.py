"""Slow drift of the force/torque sensor's offset (bias), estimated in free air.

The JR3 offset wanders with temperature during a session. In free air the
gravity-compensated wrench (:func:`surfid.wrench.gravity.compensate_gravity`) should be
zero; whatever remains is the offset. :func:`estimate_bias_drift` takes the
10 %-trimmed mean of the compensated wrench over every free-air stretch
(before, between and after contacts; long stretches in chunks): nearly as
efficient as the mean for the sensor's Gaussian noise (the median needs 1.6
times the samples for the same precision) and robust to spikes. It
interpolates the knots smoothly across
the contacts (PCHIP, or linear; constant before the first and after the last
knot) and reports the drift size. :func:`remove_bias_drift` subtracts it from
a :class:`~surfid.io.records.ProbeLog` and records a provenance
:class:`~surfid.io.records.Note`.

The estimate is only as good as the payload model: a wrong mass or COG leaves
a pose-dependent residual that would be read as drift, so calibrate the
payload first (:mod:`surfid.calibration.payload`). See ``docs/wrench.md``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._records import frozen
from surfid._validate import as_joints, as_wrench
from surfid.errors import CalibrationError
from surfid.io.records import Note, ProbeLog
from surfid.robot.model import Payload, RobotModel
from surfid.wrench.filtering import stretches
from surfid.wrench.free_air import free_air_mask, usable_samples
from surfid.wrench.gravity import WRENCH_LABELS, compensate_gravity

KNOT_TRIM = 0.1
"""Fraction cut from each end of a free-air chunk's sorted values before
averaging (per component) for a bias knot."""

KNOT_NOISE_FACTOR = 1.03
"""Standard error of a knot in units of sigma / sqrt(samples): the 10 %-trimmed
mean of Gaussian noise has an asymptotic efficiency of about 0.94 against the
mean, so 1 / sqrt(0.94) (the median's factor is sqrt(pi / 2) = 1.25)."""


def estimate_drift_rate(knot_times: ArrayLike, knots: ArrayLike, knot_sigma: ArrayLike, *,
                        prior: float, prior_knots: float = 2.0) -> float:
    """Random-walk rate [N/sqrt(s)] of the offset drift, from how well knots predict each other.

    Each interior knot is predicted by the straight line through its two
    neighbours. For an offset that is a random walk of rate ``r`` seen
    through knots with independent errors ``s_i``, the prediction error
    ``e_i`` of knot i (gaps ``d1``, ``d2`` to its neighbours) has variance
    ``r² d1 d2 / (d1 + d2) + s_i² + (d2² s_{i-1}² + d1² s_{i+1}²) / (d1 + d2)²``
    (the Brownian bridge plus the noise of the three knots). The moment
    estimate pools every interior knot and force axis; the ``prior`` rate
    counts as ``prior_knots`` interior knots, so a short session leans on it
    and a long one on its own data. A smooth drift (a thermal one) is
    predicted almost exactly and gives a rate near zero.

    Parameters
    ----------
    knot_times : array-like, shape (k,)
        [s], increasing.
    knots : array-like, shape (k, c)
        Offsets at the knots [N] (the force axes).
    knot_sigma : array-like, shape (c,) or (k, c)
        Standard error of each knot [N].
    prior : float
        Rate assumed without data [N/sqrt(s)].
    prior_knots : float
        Weight of the prior, in interior knots.

    Returns
    -------
    float

    Examples
    --------
    A steady drift is predicted exactly; only the prior's two pseudo-knots,
    against the data's eight, remain: 0.04 sqrt(2 / 10).

    >>> t = np.arange(0.0, 100.0, 10.0)
    >>> line = np.outer(t, [0.01, 0.0, -0.005])
    >>> round(estimate_drift_rate(t, line, [0.0, 0.0, 0.0], prior=0.04, prior_knots=2.0), 4)
    0.0179
    """
    kt = np.asarray(knot_times, dtype=np.float64)
    kv = np.asarray(knots, dtype=np.float64)
    if kv.ndim == 1:
        kv = kv[:, None]
    sig = np.broadcast_to(np.asarray(knot_sigma, dtype=np.float64), kv.shape)
    k = kt.size
    if k < 3:
        return float(prior)
    d1 = kt[1:-1] - kt[:-2]
    d2 = kt[2:] - kt[1:-1]
    span = d1 + d2
    ok = (d1 > 0) & (d2 > 0)
    if not np.any(ok):
        return float(prior)
    pred = (d2[:, None] * kv[:-2] + d1[:, None] * kv[2:]) / span[:, None]
    e2 = (kv[1:-1] - pred) ** 2
    noise = (sig[1:-1] ** 2 + (d2[:, None] ** 2 * sig[:-2] ** 2
                               + d1[:, None] ** 2 * sig[2:] ** 2) / span[:, None] ** 2)
    bridge = (d1 * d2 / span)[:, None]
    n_axes = kv.shape[1]
    excess = float(np.sum((e2 - noise)[ok]))
    exposure = float(np.sum(np.broadcast_to(bridge, e2.shape)[ok]))
    mean_bridge = exposure / (np.count_nonzero(ok) * n_axes)
    w0 = prior_knots * n_axes * mean_bridge  # the prior as that many interior knots
    q = (excess + prior**2 * w0) / (exposure + w0)
    return float(math.sqrt(max(q, 0.0)))

Interpolation = Literal["smooth", "pchip", "linear"]

DIFFUSE_LEVEL = 10.0
"""Prior standard deviation [N] of the drift's level at the first knot (diffuse)."""

DIFFUSE_RATE = 0.01
"""Default prior standard deviation [N/s] of the drift's rate at the first knot
(the robot description's ``[sensor] drift_rate_sigma_mN_per_s``)."""



@dataclass(frozen=True, slots=True, kw_only=True)
class BiasDrift:
    """The sensor offset over time, from free-air stretches.

    Attributes
    ----------
    knot_times : ndarray, shape (k,)
        Times [s] of the per-chunk trimmed means.
    knots : ndarray, shape (k, 6)
        Offset [N, N·m] in S at the knots.
    stretches : tuple of (float, float)
        Free-air stretches used, ``(t_start, t_stop)`` [s].
    method : {"smooth", "pchip", "linear"}
        Interpolation across the contacts: ``"smooth"`` the force axes'
        posterior mean under a smooth-drift prior (:func:`smooth_posterior`;
        the moments PCHIP), else through the knots.
    n_free, n_contact : int
        Samples judged in free air / in contact (or near it).
    knot_sigma : ndarray, shape (k, 3) or None
        Standard error [N] of each knot's force components.
    rate_walk, level_walk, rate_sigma : float
        Prior of the force drift (:func:`drift_kernel`): densities of its
        rate's random walk [N/s^1.5] and of a rough random walk [N/sqrt(s)]
        (both widened by ``process_scale``), the rate's spread [N/s].
    process_scale : ndarray, shape (3,)
        Factor (>= 1) by which each force axis' knots asked the prior's
        variance to be widened (:func:`_process_scale`).
    """

    knot_times: NDArray[np.float64]
    knots: NDArray[np.float64]
    stretches: tuple[tuple[float, float], ...]
    method: Interpolation
    n_free: int
    n_contact: int
    knot_sigma: NDArray[np.float64] | None = None
    rate_walk: float = 0.0
    level_walk: float = 0.0
    rate_sigma: float = DIFFUSE_RATE
    process_scale: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.knot_sigma is not None:
            object.__setattr__(self, "knot_sigma", frozen(self.knot_sigma))
        if self.process_scale is not None:
            object.__setattr__(self, "process_scale", frozen(self.process_scale))
        object.__setattr__(self, "knot_times", frozen(self.knot_times))
        object.__setattr__(self, "knots", frozen(self.knots))
        object.__setattr__(self, "stretches", tuple(tuple(s) for s in self.stretches))
        if self.knots.shape != (self.knot_times.shape[0], 6) or self.knot_times.size == 0:
            raise ValueError(f"knots: expected shape (k>0, 6), got {self.knots.shape}")
        if self.method == "smooth" and self.knot_sigma is None:
            raise ValueError("method 'smooth' needs knot_sigma")

    @property
    def drift(self) -> NDArray[np.float64]:
        """Max minus min of the offset per axis [N, N·m], shape (6,)."""
        return self.knots.max(axis=0) - self.knots.min(axis=0)

    @property
    def drift_force(self) -> NDArray[np.float64]:
        """Force drift per axis [N], shape (3,)."""
        return self.drift[:3]

    @property
    def drift_torque(self) -> NDArray[np.float64]:
        """Torque drift per axis [N·m], shape (3,)."""
        return self.drift[3:]

    def offset(self, t: ArrayLike) -> NDArray[np.float64]:
        """Interpolated offset [N, N·m] in S at times ``t`` (n,), shape (n, 6)."""
        t = np.asarray(t, dtype=np.float64)
        kt, kv = self.knot_times, self.knots
        if kt.size == 1:
            return np.broadcast_to(kv[0], (*t.shape, 6)).copy()
        if self.method == "smooth" and self.knot_sigma is not None:
            from scipy.interpolate import PchipInterpolator

            tc = np.clip(t, kt[0], kt[-1])
            out = np.empty((*t.shape, 6))
            if kt.size == 1:
                out[..., 3:] = kv[0, 3:]
            elif kt.size == 2:
                out[..., 3:] = np.stack([np.interp(tc, kt, kv[:, c]) for c in range(3, 6)], -1)
            else:
                out[..., 3:] = PchipInterpolator(kt, kv[:, 3:], axis=0)(tc)
            out[..., :3] = smooth_posterior(self, t.reshape(-1))[0].reshape(*t.shape, 3)
            return out
        tc = np.clip(t, kt[0], kt[-1])  # constant outside the knots
        if self.method == "linear" or kt.size == 2:
            return np.stack([np.interp(tc, kt, kv[:, c]) for c in range(6)], axis=-1)
        from scipy.interpolate import PchipInterpolator

        return PchipInterpolator(kt, kv, axis=0)(tc)

    def note(self) -> Note:
        """Provenance entry for the log's notes."""
        f = ", ".join(f"{x:.3f}" for x in self.drift_force)
        m = ", ".join(f"{x:.4f}" for x in self.drift_torque)
        return Note(
            kind="repair",
            step="wrench",
            message=(
                f"sensor bias drift removed ({self.method} through {self.knots.shape[0]} "
                f"free-air means in {len(self.stretches)} stretches): drift (max-min) "
                f"force [{f}] N, torque [{m}] N*m"
            ),
            count=self.n_free + self.n_contact,
        )

    def to_dict(self) -> dict:
        """JSON-ready dict (SI)."""
        return {
            "method": self.method,
            "drift": dict(zip(WRENCH_LABELS, self.drift.tolist(), strict=True)),
            "knot_times_s": self.knot_times.tolist(),
            "knots": self.knots.tolist(),
            "stretches": [{"t_start": a, "t_stop": b} for a, b in self.stretches],
            "n_free": self.n_free,
            "n_contact": self.n_contact,
        }


PROCESS_SCALE_QUANTILE = 0.95
"""The knots widen the drift prior (:func:`_process_scale`) only when their
chi-square about the smooth fit exceeds this quantile of its distribution."""


def drift_kernel(s: ArrayLike, t: ArrayLike, t0: float, rate_walk: float,
                 level_walk: float = 0.0, rate_sigma: float = DIFFUSE_RATE) -> NDArray[np.float64]:
    """Prior covariance [N²] of one force axis of the drift between times s and t.

    A diffuse level (:data:`DIFFUSE_LEVEL`) and a rate of spread
    ``rate_sigma`` [N/s] at ``t0``, an integrated random walk (the rate wandering with
    density ``rate_walk`` [N/s^1.5]: ``q min² (3 max - min) / 6``) and a
    rough random walk (``level_walk`` [N/sqrt(s)]: ``q min``); times before
    ``t0`` count as ``t0``. Its posterior mean through the knots is a cubic
    smoothing spline: a slow thermal drift is smooth over the seconds between
    two free-air stretches, so all knots of a run fix the offset in every
    contact, not only the two around it.
    """
    u = np.maximum(np.asarray(s, np.float64) - t0, 0.0)[:, None]
    v = np.maximum(np.asarray(t, np.float64) - t0, 0.0)[None, :]
    lo, hi = np.minimum(u, v), np.maximum(u, v)
    return (DIFFUSE_LEVEL**2 + rate_sigma**2 * u * v
            + rate_walk**2 * lo * lo * (3.0 * hi - lo) / 6.0 + level_walk**2 * lo)


def _gp_parts(kt, sig, rate_walk, level_walk, scale=1.0, rate_sigma=DIFFUSE_RATE):
    k = drift_kernel(kt, kt, float(kt[0]), rate_walk * math.sqrt(scale),
                     level_walk * math.sqrt(scale), rate_sigma)
    return k + np.diag(np.maximum(sig, 1e-6) ** 2)


def smooth_posterior(bias: BiasDrift, t: ArrayLike, *, cov: bool = False):
    """Posterior mean [N] (m, 3) of the force drift at times t and, with
    ``cov``, its posterior covariance per axis (3, m, m) [N²], given the
    knots, their standard errors and the drift prior (:func:`drift_kernel`)."""
    t = np.asarray(t, np.float64).reshape(-1)
    kt = np.asarray(bias.knot_times, np.float64)
    kv = np.asarray(bias.knots, np.float64)[:, :3]
    sig = np.asarray(bias.knot_sigma, np.float64)
    scale = np.ones(3) if bias.process_scale is None else np.asarray(bias.process_scale)
    mean = np.empty((t.size, 3))
    covs = np.empty((3, t.size, t.size)) if cov else None
    t0 = float(kt[0])
    for c in range(3):
        rw, lw = bias.rate_walk * math.sqrt(scale[c]), bias.level_walk * math.sqrt(scale[c])
        rs = bias.rate_sigma
        kk = drift_kernel(kt, kt, t0, rw, lw, rs) + np.diag(np.maximum(sig[:, c], 1e-6) ** 2)
        ks = drift_kernel(t, kt, t0, rw, lw, rs)
        # the level's diffuse prior cancels in the mean: subtract the knots' mean
        # for round-off
        ref = float(np.mean(kv[:, c]))
        sol = np.linalg.solve(kk, np.column_stack([kv[:, c] - ref, ks.T]))
        mean[:, c] = ref + ks @ sol[:, 0]
        if cov:
            p = drift_kernel(t, t, t0, rw, lw, rs) - ks @ sol[:, 1:]
            covs[c] = 0.5 * (p + p.T)
    return mean, covs


def _process_scale(kt, kv, sig, rate_walk, level_walk, rate_sigma=DIFFUSE_RATE) -> np.ndarray:
    """Per force axis, the factor (>= 1) on the drift prior's variance that the knots ask for.

    The knots' chi-square about the prior, ``y (K + S)⁻¹ y`` with the level
    and rate diffuse (k - 2 degrees of freedom), follows its distribution when
    the prior is right; only when it exceeds the
    :data:`PROCESS_SCALE_QUANTILE` quantile (a rougher drift than the robot
    description states, or a disturbed knot) is the prior widened until the
    chi-square equals its degrees of freedom.
    """
    from scipy.stats import chi2

    k = kt.size
    out = np.ones(3)
    dof = k - 2
    if dof < 1 or (rate_walk <= 0 and level_walk <= 0):
        return out
    limit = float(chi2.ppf(PROCESS_SCALE_QUANTILE, dof))
    for c in range(3):
        y = kv[:, c] - float(np.mean(kv[:, c]))

        def stat(a, c=c, y=y):
            return float(y @ np.linalg.solve(
                _gp_parts(kt, sig[:, c], rate_walk, level_walk, a, rate_sigma), y))

        if stat(1.0) <= limit:
            continue
        lo, hi = 0.0, 12.0  # log10 of the factor
        if stat(10.0**hi) > dof:
            out[c] = 10.0**hi
            continue
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if stat(10.0**mid) > dof else (lo, mid)
        out[c] = 10.0**hi
    return out



def estimate_bias_drift(
    robot: RobotModel,
    t: ArrayLike,
    q: ArrayLike,
    wrench_s: ArrayLike,
    valid: ArrayLike | None = None,
    *,
    payload: Payload | None = None,
    free_air: ArrayLike | None = None,
    method: Interpolation = "smooth",
    chunk: float = 2.0,
    min_duration: float = 0.5,
    contact_force: float = 2.0,
    margin: float = 0.2,
    passes: int = 2,
    compensated: ArrayLike | None = None,
) -> BiasDrift:
    """Estimate the sensor offset's slow variation from the free-air stretches.

    Parameters
    ----------
    robot : RobotModel
    t : array-like, shape (n,)
        [s].
    q : array-like, shape (n, 6)
        Joint angles [rad].
    wrench_s : array-like, shape (n, 6)
        Reset-zeroed readings in S [N, N·m].
    valid : array-like of bool, shape (n,), optional
    payload : Payload, optional
        Default ``robot.payload`` (calibrate it first).
    free_air : array-like of bool, shape (n,), optional
        Which samples are in free air; default from :func:`free_air_mask`,
        refined over ``passes`` passes against the drifting offset.
    method : {"pchip", "linear"}
        Interpolation between knots.
    chunk : float
        Free-air stretches longer than this [s] give one knot per chunk.
    min_duration : float
        Shorter free-air stretches [s] are ignored.
    contact_force, margin : float
        Contact test (:func:`free_air_mask`) [N], [s].
    passes : int
        Detection/estimation passes when ``free_air`` is not given.
    compensated : array-like, shape (n, 6), optional
        The gravity-compensated wrench [N, N·m] in S
        (``compensate_gravity(robot, q, wrench_s, payload)``), when the caller
        has it already (the pipeline: gravity is compensated once per run).

    Returns
    -------
    BiasDrift

    Raises
    ------
    CalibrationError
        If no free-air stretch of ``min_duration`` exists.
    """
    if method not in ("smooth", "pchip", "linear"):
        raise ValueError(f"method: expected 'smooth', 'pchip' or 'linear', got {method!r}")
    t = np.asarray(t, dtype=np.float64)
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    ok = usable_samples(t, q, w, valid)
    comp = np.full_like(w, np.nan)
    if compensated is None:
        comp[ok] = compensate_gravity(robot, q[ok], w[ok], payload)
    else:
        comp[ok] = as_wrench(compensated, "compensated")[ok]
    offset = None
    result = None
    n_pass = 1 if free_air is not None else max(int(passes), 1)
    for _ in range(n_pass):
        if free_air is not None:
            free = ok & np.asarray(free_air, bool)
        else:
            free = free_air_mask(robot, t, q, w, ok, payload=payload, offset=offset,
                                 contact_force=contact_force, margin=margin)
        result = _knots(t, comp, free, ok, method, chunk, min_duration)
        if method == "smooth":
            rw, lw = robot.sensor.drift_rate_walk, robot.sensor.drift_walk
            rs = robot.sensor.drift_rate_sigma
            sc = _process_scale(result.knot_times, result.knots, result.knot_sigma, rw, lw, rs)
            result = replace(result, rate_walk=rw, level_walk=lw, rate_sigma=rs,
                             process_scale=sc)
        offset = result.offset(t)
    return result  # type: ignore[return-value]


def _knots(t, comp, free, ok, method, chunk, min_duration) -> BiasDrift:
    from scipy.stats import trim_mean

    times, values, spans, sigmas = [], [], [], []
    for a, b in stretches(t, free):
        dur = t[b - 1] - t[a]
        if dur < min_duration:
            continue
        spans.append((float(t[a]), float(t[b - 1])))
        k = max(1, int(math.floor(dur / chunk))) if chunk > 0 else 1
        edges = np.linspace(a, b, k + 1).round().astype(int)
        for lo, hi in itertools.pairwise(edges):
            if hi > lo:
                with np.errstate(over="ignore", invalid="ignore"):
                    value = trim_mean(comp[lo:hi], KNOT_TRIM, axis=0)
                if not np.all(np.isfinite(value)):
                    # absurd readings (1e308) overflow the mean: no knot there
                    continue
                times.append(float(np.mean(t[lo:hi])))
                values.append(value)
                f = comp[lo:hi, :3]
                f = f[np.isfinite(f).all(axis=1)]
                mad = 1.4826 * np.median(np.abs(f - np.median(f, axis=0)), axis=0)
                sigmas.append(KNOT_NOISE_FACTOR * mad / math.sqrt(max(f.shape[0], 1)))
    if not times:
        raise CalibrationError(
            f"no free-air stretch of at least {min_duration:g} s with finite readings "
            "found "
            f"({int(np.count_nonzero(free))} free-air samples): cannot estimate the bias"
        )
    n_free = int(np.count_nonzero(free))
    return BiasDrift(
        knot_times=np.array(times), knots=np.array(values), stretches=tuple(spans),
        method=method, n_free=n_free, n_contact=int(np.count_nonzero(ok)) - n_free,
        knot_sigma=np.array(sigmas),
    )


def remove_bias_drift(
    robot: RobotModel, log: ProbeLog, **options
) -> tuple[ProbeLog, BiasDrift]:
    """Subtract the estimated offset drift from a log's wrench.

    The returned log's ``wrench`` is ``wrench - offset(t)`` (still in S,
    still to be gravity-compensated, now with zero offset); its notes gain
    :meth:`BiasDrift.note`.

    Parameters
    ----------
    robot : RobotModel
    log : ProbeLog
    **options
        Passed to :func:`estimate_bias_drift`.

    Returns
    -------
    (ProbeLog, BiasDrift)

    Examples
    --------
    >>> from surfid.robot import load_robot
    >>> from surfid.wrench.gravity import gravity_wrench, reset_wrench
    >>> robot = load_robot("irb2000")
    >>> t = np.arange(0, 20, 0.005)
    >>> q = np.zeros((t.size, 6)); q[:, 4] = np.radians(30)
    >>> drift = np.outer(t / 20, [1.0, 0, 0, 0, 0, 0])  # 1 N over 20 s
    >>> w = gravity_wrench(robot, q) - reset_wrench(robot) + drift
    >>> log = ProbeLog(t=t, q=q, wrench=w)
    >>> fixed, bias = remove_bias_drift(robot, log)
    >>> round(float(bias.drift_force[0]), 1)
    0.9
    >>> fixed.notes[-1].kind
    'repair'
    """
    bias = estimate_bias_drift(robot, log.t, log.q, log.wrench, log.valid, **options)
    w = np.array(log.wrench, dtype=np.float64)
    ok = log.valid
    w[ok] = w[ok] - bias.offset(log.t[ok])
    return replace(log, wrench=w).with_notes(bias.note()), bias


__all__ = ["BiasDrift", "estimate_bias_drift", "free_air_mask", "remove_bias_drift"]
