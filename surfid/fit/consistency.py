"""Do the normals agree with the points? A test, and what to do when they do not.

A refinement on points and normals (:mod:`surfid.fit.refine`) is efficient
only if both are unbiased. Normals with a systematic error (friction left in
a force direction, a bending tool, normals estimated by PCA from noisy points
near the edges of a scan) pull the parameters they share with the points
further than the stated uncertainty allows: on a small cap or a short arc the
normals carry most of the information, so their bias becomes the fit's.

The test (:func:`normals_consistency`) is Hausman's: under consistency the
points-only and the points+normals estimates differ only by noise, with
covariance ``Cov(θ_p) - Cov(θ_pn)``. No second solve is needed: at the
joint optimum the points' and the normals' shares of the gradient fix both
solutions to first order. In coordinates φ where the total information
``I_d + I_n`` is the identity and the points' information is ``diag(μ)``
(the normals' ``diag(1 - μ)``), the points-only and normals-only solutions
differ by ``d_j`` with variance ``1 / (μ_j (1 - μ_j))``, and
``T = Σ d_j² μ_j (1 - μ_j)`` is χ² with as many degrees of freedom as
directions tested: those both fix (a plane's tilt, a cylinder's axis, a
sphere's centre; the normals know nothing of an offset or a radius, which
they pull only through the others), leaving out directions in which the
points carry less than :data:`MIN_POINTS_SHARE` of the information.

By default the points are independent, as the fitter's covariance assumes:
the test asks whether the normals pull the fit beyond its **stated**
uncertainty. Where the points are a series with correlated errors and the
stated uncertainty accounts for it (contact points along a probing path; the
pipeline inflates the covariance by their autocorrelation time), the
refinements run inside :func:`correlated_order`, and ``T`` is divided by the
integrated autocorrelation time of the **distance** residuals in the given
order (the effective sample size, :func:`residual_tau`). The normals' own
autocorrelation is not used: a systematic normal error is exactly an
infinitely correlated normal noise, and dividing by it would hide what the
test is for.

When the test fails (p < :data:`ALPHA`), :func:`reconcile_normals` divides
the normals' information in the tested directions by ``f²``, ``f`` chosen so
that ``T / τ`` equals its expectation (the degrees of freedom), moves the
model by Gauss-Newton steps of that problem and widens the covariance to
cover the discrepancy that is left (``Δ Δᵀ / τ``, Δ the points-only
Gauss-Newton step from the result). The record (:class:`NormalsCheck`) goes
on the fit (``SurfaceFit.normals_check``). Consistent data are left exactly
as they were. :func:`recheck_with_systematic` tests again allowing for a
modelled systematic error (the pipeline's sensor offset), and the pipeline
turns what still fails into a warning of the report. See
``docs/fitting.md``.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .local import (
    PARAM_NAMES,
    NormalEquations,
    local_parameters,
    normal_equations,
    plane_equations,
    plane_moments,
    residuals,
)
from .primitives import Primitive

__all__ = [
    "ALPHA",
    "MAX_SIGMA_N_FACTOR",
    "MIN_POINTS_SHARE",
    "NormalsCheck",
    "check_equations",
    "correlated_order",
    "normals_consistency",
    "order_tau",
    "recheck_with_systematic",
    "reconcile_normals",
    "residual_tau",
]

ALPHA = 0.01
"""False-alarm probability of the consistency test (its size, by design)."""

MAX_SIGMA_N_FACTOR = 1000.0
"""Largest factor on σ_n when down-weighting inconsistent normals (they are
then practically unused)."""

MIN_POINTS_SHARE = 0.01
"""Directions of the parameters in which the points carry less than this share
of the information are not tested (nor corrected): there the points-only
solution is governed by its nonlinearity (a sphere seen along one ring), and the
points could not replace the normals anyway."""

_NO_NORMALS = 1e-9  # directions the normals do not see at all (offset, radius)

_IN_ORDER: contextvars.ContextVar[bool] = contextvars.ContextVar(
    "surfid_fit_correlated_order", default=False)


@contextlib.contextmanager
def correlated_order() -> Iterator[None]:
    """Treat the points given to refinements in this block as a series.

    Inside it, the consistency test of every refinement divides its statistic
    by the autocorrelation time of the distance residuals in the order the
    points were given (:func:`residual_tau`), for points whose errors are
    correlated along that order and whose stated uncertainty is inflated to
    match (:func:`surfid.fit.probing.inflate_for_correlation`, as the
    pipeline does). Outside, the points are independent (τ = 1), as the
    fitter's covariance assumes. Context-local (threads and tasks each have
    their own); nothing random depends on it.

    Examples
    --------
    >>> with correlated_order():
    ...     round(order_tau(np.repeat([1.0, -1.0, 2.0, 0.5] * 50, 10)), 0) > 5
    True
    >>> order_tau(np.repeat([1.0, -1.0] * 100, 10))
    1.0
    """
    token = _IN_ORDER.set(True)
    try:
        yield
    finally:
        _IN_ORDER.reset(token)


def order_tau(d: NDArray[np.float64]) -> float:
    """τ for the test: :func:`residual_tau` of ``d`` inside :func:`correlated_order`, else 1."""
    return residual_tau(d) if _IN_ORDER.get() else 1.0


@dataclass(frozen=True, slots=True, kw_only=True)
class NormalsCheck:
    """Outcome of the consistency test of normals against points.

    Attributes
    ----------
    statistic : float
        ``T / τ`` at the points+normals optimum (χ² with ``dof`` degrees of
        freedom when the normals agree with the points).
    dof : int
        Degrees of freedom: the parameters both points and normals fix.
    p_value : float
        Probability of a statistic at least this large under consistency.
    tau : float
        ``T`` was divided by it: 1 (independent points), or inside
        :func:`correlated_order` the integrated autocorrelation time of the
        distance residuals in the order given.
    alpha : float
        Size of the test.
    flagged : bool
        ``p_value < alpha``: the normals were down-weighted.
    sigma_n_factor : float
        Factor applied to σ_n in the tested directions (1 when not flagged).
    statistic_after : float
        ``T / τ`` after the down-weighting (= ``statistic`` when not flagged).
    shift : mapping of str to float
        Change of each local parameter by the down-weighting [rad or m]
        (zeros when not flagged).
    stderr_before : mapping of str to float
        Standard errors of the local parameters before [rad or m] (after:
        the fit's ``stderr``).
    systematic : bool
        The statistic allows for a modelled systematic error (the sensor
        offset, :func:`recheck_with_systematic`).
    """

    statistic: float
    dof: int
    p_value: float
    tau: float
    alpha: float
    flagged: bool
    sigma_n_factor: float = 1.0
    statistic_after: float = math.nan
    shift: Mapping[str, float] = field(default_factory=dict)
    stderr_before: Mapping[str, float] = field(default_factory=dict)
    systematic: bool = False

    def __post_init__(self) -> None:
        for name in ("shift", "stderr_before"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))
        if math.isnan(self.statistic_after):
            object.__setattr__(self, "statistic_after", float(self.statistic))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (SI)."""
        return {
            "statistic": float(self.statistic),
            "dof": int(self.dof),
            "p_value": float(self.p_value),
            "tau": float(self.tau),
            "alpha": float(self.alpha),
            "flagged": bool(self.flagged),
            "sigma_n_factor": float(self.sigma_n_factor),
            "statistic_after": float(self.statistic_after),
            "shift": {k: float(v) for k, v in self.shift.items()},
            "stderr_before": {k: float(v) for k, v in self.stderr_before.items()},
            "systematic": bool(self.systematic),
        }

    def describe(self) -> str:
        """One sentence for a report: the statistic and what was done (mm, degrees)."""
        text = (f"χ² = {self.statistic:.1f} on {self.dof} dof, p = {self.p_value:.1e}, "
                f"with the effective sample size n / {self.tau:.1f}")
        if not self.flagged:
            return f"the normals agree with the points ({text})"
        moved = []
        for name, before in self.stderr_before.items():
            shift = float(self.shift.get(name, 0.0))
            if not (math.isfinite(before) and before > 0.0 and abs(shift) >= before):
                continue
            unit, scale = ("°", 180.0 / math.pi) if name.startswith("tilt") else (" mm", 1e3)
            moved.append(f"{name} {shift * scale:+.3g}{unit} ({abs(shift) / before:.2g}× its "
                         "stderr before)")
        what = (("moved " + ", ".join(moved)) if moved
                else "moved no parameter by more than its stderr")
        return (f"its normals disagree with its points ({text}): the normals were "
                f"down-weighted (σ_n × {self.sigma_n_factor:.3g} in the directions both fix), "
                f"which {what}, and the stderr widened to cover the remaining discrepancy")


# --------------------------------------------------------------------------
# the statistic


@dataclass(frozen=True, slots=True)
class _Split:
    """Points' and normals' information in common directions.

    ``basis`` (k, r) maps whitened coordinates φ to local parameters
    (θ = basis φ) with ``basisᵀ (I_d + I_n) basis = 1``,
    ``basisᵀ I_d basis = diag(mu)`` and ``basisᵀ I_n basis = diag(1 - mu)``;
    ``g_d``, ``g_n`` (r,) are the points' and the normals' gradients in φ.
    """

    basis: NDArray[np.float64]
    mu: NDArray[np.float64]
    g_d: NDArray[np.float64]
    g_n: NDArray[np.float64]
    tested: NDArray[np.bool_]

    def discrepancy(self) -> NDArray[np.float64]:
        """Points-only minus normals-only solution in the tested directions (φ)."""
        mu, t = self.mu[self.tested], self.tested
        return self.g_n[t] / (1.0 - mu) - self.g_d[t] / mu


def _split(eq: NormalEquations, sd: float, sn: float) -> _Split:
    a = eq.h_d / sd**2
    b = eq.h_n / sn**2
    info = a + b
    scale = np.sqrt(np.maximum(np.diag(info), 0.0))
    scale = np.where(scale > 0.0, scale, 1.0)
    lam, v = np.linalg.eigh(info / np.outer(scale, scale))
    keep = lam > 1e-12 * max(float(lam.max(initial=0.0)), 1e-300)
    w = (v[:, keep] / np.sqrt(lam[keep])) / scale[:, None]  # (k, r): wᵀ I w = 1
    mu, u = np.linalg.eigh(w.T @ a @ w)
    basis = w @ u
    mu = np.clip(mu, 0.0, 1.0)
    tested = (mu >= MIN_POINTS_SHARE) & (mu <= 1.0 - _NO_NORMALS)
    return _Split(basis, mu, basis.T @ (eq.g_d / sd**2), basis.T @ (eq.g_n / sn**2), tested)


def _statistic(sp: _Split, tau: float, f: float = 1.0) -> float:
    """``T / τ`` with the normals' information divided by ``f²`` (tested directions):
    the discrepancy of the points-only and normals-only solutions against its
    variance ``1/μ + f²/(1 - μ)``."""
    mu = sp.mu[sp.tested]
    d = sp.discrepancy()
    return float(np.sum(d * d / (1.0 / mu + f * f / (1.0 - mu))) / tau)


def _chi2_sf(x: float, dof: int) -> float:
    """Survival function of χ² with an integer number of degrees of freedom
    (closed forms: Poisson sum for even, erfc plus a finite series for odd)."""
    if dof <= 0:
        return 1.0
    x = max(float(x), 0.0)
    if dof % 2 == 0:
        term, total = 1.0, 1.0
        for j in range(1, dof // 2):
            term *= 0.5 * x / j
            total += term
        return float(min(math.exp(-0.5 * x) * total, 1.0))
    total = math.erfc(math.sqrt(0.5 * x))
    term = math.sqrt(x)
    series = 0.0
    for j in range(1, (dof - 1) // 2 + 1):
        if j > 1:
            term *= x / (2 * j - 1)
        series += term
    return float(min(total + math.sqrt(2.0 / math.pi) * math.exp(-0.5 * x) * series, 1.0))


_SHORT_LAGS = 64  # lags summed directly before handing over to the FFT


def residual_tau(d: NDArray[np.float64]) -> float:
    """Integrated autocorrelation time of residuals ``d`` (m,) in their order.

    The same estimator as :func:`surfid.fit.probing.autocorrelation_time`
    (``1 + 2 Σ ρ_k`` up to the first non-positive ρ_k, at most m / 10 lags),
    with the first :data:`_SHORT_LAGS` lags summed directly: independent
    residuals stop after a lag or two, so this costs two passes instead of
    two FFTs of twice the length.
    """
    from .probing import autocorrelation_time

    x = np.asarray(d, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = x.size
    if n < 8:
        return 1.0
    x = x - float(np.einsum("i->", x)) / n
    var = float(np.einsum("i,i->", x, x))
    if var <= 0.0:
        return 1.0
    k_max = min(max(1, n // 10), n - 1)
    tau = 1.0
    for k in range(1, min(k_max, _SHORT_LAGS) + 1):
        rho = float(np.einsum("i,i->", x[:-k], x[k:])) / var
        if rho <= 0.0:
            return max(tau, 1.0)
        tau += 2.0 * rho
    if k_max <= _SHORT_LAGS:
        return max(tau, 1.0)
    return float(autocorrelation_time(x))


def _equations(model: Primitive, frame: NDArray[np.float64], x: NDArray[np.float64],
               n: NDArray[np.float64], w: NDArray[np.float64]) -> NormalEquations:
    if model.kind == "plane":
        return plane_equations(frame, plane_moments(x, n, w))
    return normal_equations(model, frame, x, n, w)


def normals_consistency(
    model: Primitive,
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    sigma_d: float,
    sigma_n: float,
    *,
    eq: NormalEquations | None = None,
    tau: float | None = None,
    alpha: float = ALPHA,
) -> NormalsCheck:
    """The Hausman test of normals against points at a points+normals optimum.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        The refined model (the optimum of points and normals with these noise
        levels).
    points, normals : ndarray, shape (m, 3)
        The inliers [m] and their unit normals, in acquisition order (the
        order matters only through ``tau``).
    weights : ndarray, shape (m,)
    sigma_d, sigma_n : float
        Noise levels of the refinement [m], [rad per axis].
    eq : NormalEquations, optional
        The normal equations at ``model`` (in ``model.frame(centroid)``) if
        already computed.
    tau : float, optional
        Autocorrelation time to divide ``T`` by; default 1, or inside
        :func:`correlated_order` that of the distance residuals in the given
        order.
    alpha : float, optional
        Size of the test.

    Returns
    -------
    NormalsCheck
        Not flagged or flagged; nothing is changed here.

    Examples
    --------
    >>> import numpy as np
    >>> from surfid.fit.primitives import Plane
    >>> rng = np.random.default_rng(0)
    >>> x = np.column_stack([rng.uniform(-0.1, 0.1, (500, 2)), rng.normal(0, 3e-4, 500)])
    >>> tilted = np.tile([np.sin(0.1), 0.0, np.cos(0.1)], (500, 1))  # 5.7° off
    >>> c = normals_consistency(Plane(normal=[0, 0, 1], offset=0.0), x, tilted,
    ...                         np.ones(500), 3e-4, 0.05)
    >>> c.dof, c.flagged
    (2, True)
    """
    w = np.asarray(weights, dtype=np.float64)
    if eq is None:
        centre = np.einsum("ij,i->j", points, w) / float(np.sum(w))
        eq = _equations(model, model.frame(centre), points, normals, w)
    if tau is None:
        tau = order_tau(residuals(model, points, None)[0]) if _IN_ORDER.get() else 1.0
    return check_equations(eq, sigma_d, sigma_n, tau=tau, alpha=alpha)


def check_equations(eq: NormalEquations, sigma_d: float, sigma_n: float, *,
                    tau: float = 1.0, alpha: float = ALPHA) -> NormalsCheck:
    """:func:`normals_consistency` from the normal equations at the optimum
    and a given autocorrelation time ``tau`` (>= 1)."""
    t = max(float(tau), 1.0)
    sp = _split(eq, sigma_d, sigma_n)
    dof = int(np.count_nonzero(sp.tested))
    stat = _statistic(sp, t)
    p = _chi2_sf(stat, dof)
    return NormalsCheck(statistic=stat, dof=dof, p_value=p, tau=t, alpha=float(alpha),
                        flagged=bool(dof > 0 and p < alpha))


# --------------------------------------------------------------------------
# down-weighting


def reconcile_normals(
    model: Primitive,
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    sigma_d: float,
    sigma_n: float,
    check: NormalsCheck,
    covariance: NDArray[np.float64],
    *,
    max_steps: int = 6,
) -> tuple[Primitive, NDArray[np.float64], NDArray[np.float64], NormalsCheck]:
    """Down-weight inconsistent normals and widen the covariance.

    In the directions the test checks, the normals' information is divided
    by ``f²``, ``f >= 1`` chosen so that ``T / τ`` falls to its expectation
    (the degrees of freedom). The model then moves towards the points-only
    solution by Gauss-Newton steps of that down-weighted problem (the
    directions not tested keep their full normal weight, so a direction the
    points alone fix badly cannot wander off), and the covariance becomes
    that of the down-weighted estimate plus the square of what is left of the
    discrepancy, ``Δ Δᵀ / τ`` (Δ: the points-only Gauss-Newton step from the
    result), in each tested direction.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        The points+normals optimum that failed the test.
    points, normals : ndarray, shape (m, 3)
        Its inliers [m] and their unit normals.
    weights : ndarray, shape (m,)
    sigma_d, sigma_n : float
        Noise levels of the refinement [m], [rad per axis].
    check : NormalsCheck
        The failed test (:func:`normals_consistency`).
    covariance : ndarray, shape (k, k)
        The covariance of ``model`` [rad², m²].
    max_steps : int, optional
        Gauss-Newton steps at most.

    Returns
    -------
    model : Plane, Cylinder or Sphere
        The corrected model.
    frame : ndarray, shape (4, 4)
        Its local-parameter frame, ``model.frame(centroid)``.
    covariance : ndarray, shape (k, k)
        The widened covariance of the local parameters in ``frame``.
    check : NormalsCheck
        The record completed with the factor, the shift and the old stderr.
    """
    from .local import model_from_local

    names = PARAM_NAMES[model.kind]
    tau = check.tau
    x, n, w = points, normals, weights
    centre = np.einsum("ij,i->j", x, w) / float(np.sum(w))
    frame = model.frame(centre)
    eq = _equations(model, frame, x, n, w)
    sp = _split(eq, sigma_d, sigma_n)
    target = float(check.dof)
    lo, hi = 0.0, math.log(MAX_SIGMA_N_FACTOR)
    if _statistic(sp, tau, MAX_SIGMA_N_FACTOR) > target:
        lo = hi
    for _ in range(60):  # bisection on ln f (T decreases with f)
        if hi - lo < 1e-6:
            break
        mid = 0.5 * (lo + hi)
        if _statistic(sp, tau, math.exp(mid)) > target:
            lo = mid
        else:
            hi = mid
    f = math.exp(hi)
    current = model
    for _ in range(max_steps):
        t = sp.tested
        f2 = np.where(t, f * f, 1.0)
        step = -(sp.g_d + sp.g_n / f2) / (sp.mu + (1.0 - sp.mu) / f2)
        try:
            cand = model_from_local(model.kind, local_parameters(current, frame)
                                    + sp.basis @ step, frame)
        except ValueError:
            break
        current = cand
        frame = current.frame(centre)
        eq = _equations(current, frame, x, n, w)
        sp = _split(eq, sigma_d, sigma_n)
        if float(step @ step) < 1e-6:
            break
    t = sp.tested
    f2 = np.where(t, f * f, 1.0)
    mu = sp.mu
    keep = mu + (1.0 - mu) / f2
    left = np.where(t, -sp.g_d / np.maximum(mu, 1e-300), 0.0)  # points-only step from here
    extra = 1.0 / keep - 1.0 + left * left / tau
    cov = np.asarray(covariance) + (sp.basis * extra) @ sp.basis.T
    shift = local_parameters(current, frame) - local_parameters(model, frame)
    old_se = np.sqrt(np.maximum(np.diag(np.asarray(covariance)), 0.0))
    done = NormalsCheck(
        statistic=check.statistic, dof=check.dof, p_value=check.p_value, tau=tau,
        alpha=check.alpha, flagged=True, sigma_n_factor=f,
        statistic_after=_statistic(sp, tau, f),
        shift={nm: float(shift[j]) for j, nm in enumerate(names)},
        stderr_before={nm: float(old_se[j]) for j, nm in enumerate(names)},
    )
    return current, frame, cov, done


# --------------------------------------------------------------------------
# modelled systematic errors (the pipeline's sensor offset)


def recheck_with_systematic(
    model: Primitive,
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    sigma_d: float,
    sigma_n: float,
    systematic: NDArray[np.float64],
    *,
    tau: float,
    alpha: float = ALPHA,
) -> NormalsCheck:
    """The test again, allowing for a modelled systematic error of the fit.

    ``systematic`` (k, k) is the covariance a modelled error common to many
    samples adds to the points+normals estimate (the sensor offset's, from
    :func:`surfid.fit.probing.offset_covariance`); such an error turns the
    force normals and moves the points together, so it also opens a gap
    between the points-only and the normals-only solutions, which is no
    inconsistency. Its share of the gap's variance is bounded per tested
    direction by ``v_j / min(μ_j, 1 - μ_j)²`` (``v_j`` its variance of the
    estimate in that direction: a perturbation of the normals alone moves the
    estimate by ``1 - μ`` times what it moves the normals-only solution, one
    of the points alone by ``μ`` times), and ``T`` is recomputed with it.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        The uncorrected points+normals optimum.
    points, normals, weights : ndarray
        Its inliers (m, 3) [m], unit normals (m, 3) and weights (m,).
    sigma_d, sigma_n : float
        Its noise levels [m], [rad per axis].
    systematic : ndarray, shape (k, k)
        Covariance of the local parameters (in ``model.frame(centroid)``) due
        to the modelled error [rad², m²].
    tau : float
        Autocorrelation time of the distance residuals.
    alpha : float, optional

    Returns
    -------
    NormalsCheck
        Not corrected (``shift`` empty); ``flagged`` if still inconsistent.
    """
    w = np.asarray(weights, dtype=np.float64)
    centre = np.einsum("ij,i->j", points, w) / float(np.sum(w))
    eq = _equations(model, model.frame(centre), points, normals, w)
    sp = _split(eq, sigma_d, sigma_n)
    t = max(float(tau), 1.0)
    info = eq.h_d / sigma_d**2 + eq.h_n / sigma_n**2
    to_phi = sp.basis.T @ info  # φ = basisᵀ I θ
    sys_phi = np.diag(to_phi @ np.asarray(systematic) @ to_phi.T)[sp.tested]
    mu = sp.mu[sp.tested]
    d = sp.discrepancy()
    var = t / (mu * (1.0 - mu)) + np.maximum(sys_phi, 0.0) / np.minimum(mu, 1.0 - mu) ** 2
    stat = float(np.sum(d * d / var))
    dof = int(d.size)
    p = _chi2_sf(stat, dof)
    return NormalsCheck(statistic=stat, dof=dof, p_value=p, tau=t, alpha=float(alpha),
                        flagged=bool(dof > 0 and p < alpha), systematic=True)
