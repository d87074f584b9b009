"""Geometric refinement of a surface model on points and normals.

:func:`refine` minimises, over the inliers,

.. math::

    \\sum_i w_i \\left[ \\frac{d_i(\\theta)^2}{\\sigma_d^2}
    + \\frac{\\lVert n_i - \\hat n(x_i; \\theta) \\rVert^2}{\\sigma_n^2} \\right]

where ``d_i`` is the true orthogonal distance [m] (not an algebraic or
squared-radius surrogate, which bias the radius) and ``n_i - n̂`` the deviation
of the measured unit normal from the model normal (two informative components
per point, each of standard deviation ``sigma_n`` [rad]). The problem is solved
by Levenberg–Marquardt on the minimal local parametrisation of
:mod:`surfid.fit.local` with analytic Jacobians, re-centring the frame after
every step. ``sigma_d`` and ``sigma_n`` are estimated from the residuals unless
given. The covariance of the local parameters is the inverse Gauss–Newton
matrix scaled by the residual variance. See ``docs/fitting.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_finite, as_points
from ..errors import FitError
from ..geometry import Cylinder, Plane, Primitive, Sphere
from ..units import DEG, MM
from .local import (
    PARAM_NAMES,
    cost_terms,
    grouped_stderr,
    model_from_local,
    normal_equations,
    residuals,
    to_frame,
)

__all__ = ["SurfaceFit", "classify", "refine", "robust_bic"]

#: marginal / conditional standard-error ratio above which a parameter is
#: flagged (it is strongly entangled with others by the probed region)
ENTANGLEMENT_LIMIT = 10.0
#: a parameter is flagged when positions alone would give a standard error
#: more than this factor larger (it is known mainly through the normals)
NORMALS_ONLY_LIMIT = 2.0

_MAX_REFINE_POINTS = 20_000  # first solve on a stride subsample above this


# --------------------------------------------------------------------------
# input checks (public boundary)


def check_inputs(
    points: ArrayLike, normals: ArrayLike, weights: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Validate points (n, 3) [m], normals (n, 3) (normalised), weights (n,)."""
    x = as_finite(as_points(points, "points"), "points")
    n = as_finite(as_points(normals, "normals"), "normals")
    if x.ndim != 2 or n.shape != x.shape:
        raise ValueError(
            f"points, normals: expected matching shapes (n, 3), got {x.shape} and {n.shape}"
        )
    norm = np.sqrt(np.einsum("ij,ij->i", n, n))
    if np.any(norm < 1e-12):
        raise ValueError(f"normals: expected non-zero vectors, {int(np.sum(norm < 1e-12))} are zero")
    n = n / norm[:, None]
    if weights is None:
        w = np.ones(x.shape[0])
    else:
        w = as_finite(np.ascontiguousarray(weights, dtype=np.float64), "weights")
        if w.shape != (x.shape[0],):
            raise ValueError(f"weights: expected shape ({x.shape[0]},), got {w.shape}")
        if np.any(w < 0.0):
            raise ValueError("weights: expected values >= 0")
    return x, n, w


def check_thresholds(distance_threshold: float, angle_threshold: float) -> tuple[float, float]:
    """Validate the inlier thresholds [m] and [rad]."""
    td, ta = float(distance_threshold), float(angle_threshold)
    if not (math.isfinite(td) and td > 0.0):
        raise ValueError(f"distance_threshold: expected a value > 0 [m], got {distance_threshold!r}")
    if not (math.isfinite(ta) and 0.0 < ta < math.pi):
        raise ValueError(f"angle_threshold: expected a value in (0, pi) [rad], got {angle_threshold!r}")
    return td, ta


def classify(
    model: Primitive,
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    distance_threshold: float,
    angle_threshold: float,
) -> NDArray[np.bool_]:
    """Inliers: ``|d| <= distance_threshold`` and angle ``<= angle_threshold``.

    Both tests must pass; they are separate, not one mixed score.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
    points, normals : ndarray, shape (n, 3)
        Positions [m] and unit normals.
    distance_threshold : float
        Orthogonal distance limit [m].
    angle_threshold : float
        Limit of the angle between measured and model normal [rad].

    Returns
    -------
    inliers : ndarray of bool, shape (n,)
    """
    d, cos = residuals(model, points, normals)
    return (np.abs(d) <= distance_threshold) & (cos >= math.cos(angle_threshold))


# --------------------------------------------------------------------------
# result


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class SurfaceFit:
    """A refined surface with its uncertainty.

    Attributes
    ----------
    model : Plane, Cylinder or Sphere
        The refined primitive (SI).
    inliers : ndarray of bool, shape (n,)
        Points used in the fit (both thresholds passed).
    n_inliers : int
    rms_m : float
        RMS orthogonal distance of the inliers [m].
    normal_rms_rad : float
        RMS angle between measured and model normals of the inliers [rad].
    sigma_d, sigma_n : float
        Noise levels used as weights: distance [m] and normal per axis [rad]
        (estimated from the residuals unless given).
    params : mapping
        Physical parameters of ``model`` (``model.to_dict()`` without kind).
    param_names : tuple of str
        Names of the local parameters (``surfid.fit.PARAM_NAMES[kind]``).
    frame : ndarray, shape (4, 4)
        Frame of the local parameters: ``model.frame(points[inliers])``.
    covariance : ndarray, shape (k, k)
        Covariance of the local parameters [rad², m²] (inf if undetermined).
    stderr : mapping of str to float
        Standard errors of the local parameters [rad or m].
    poorly_determined : tuple of str
        Local parameters the probed region fixes poorly: entangled with others
        (marginal/conditional standard error > ``ENTANGLEMENT_LIMIT``) or known
        mainly through the normals (positions alone would give a standard
        error more than ``NORMALS_ONLY_LIMIT`` times larger).
    extent : mapping of str to float
        Probed extent: plane ``size_x``, ``size_y`` [m]; cylinder ``angle``
        [rad], ``length`` [m]; sphere ``half_angle`` [rad] about the cap axis.
    bic : float
        Robust Bayesian information criterion (:func:`robust_bic`) over the
        points given to the fit; lower is better.
    n_iterations : int
        Levenberg–Marquardt iterations done.
    """

    model: Primitive
    inliers: NDArray[np.bool_]
    n_inliers: int
    rms_m: float
    normal_rms_rad: float
    sigma_d: float
    sigma_n: float
    params: Mapping[str, Any]
    param_names: tuple[str, ...]
    frame: NDArray[np.float64]
    covariance: NDArray[np.float64]
    stderr: Mapping[str, float]
    poorly_determined: tuple[str, ...]
    extent: Mapping[str, float]
    bic: float
    n_iterations: int = field(default=0)

    def __post_init__(self) -> None:
        inl = np.array(self.inliers, dtype=bool)
        k = len(self.param_names)
        frame = np.array(self.frame, dtype=np.float64)
        cov = np.array(self.covariance, dtype=np.float64)
        if inl.ndim != 1:
            raise ValueError(f"inliers: expected shape (n,), got {inl.shape}")
        if frame.shape != (4, 4):
            raise ValueError(f"frame: expected shape (4, 4), got {frame.shape}")
        if cov.shape != (k, k):
            raise ValueError(f"covariance: expected shape ({k}, {k}), got {cov.shape}")
        if int(np.count_nonzero(inl)) != int(self.n_inliers):
            raise ValueError(
                f"n_inliers: {self.n_inliers} does not match the mask ({np.count_nonzero(inl)})"
            )
        for arr in (inl, frame, cov):
            arr.setflags(write=False)
        object.__setattr__(self, "inliers", inl)
        object.__setattr__(self, "frame", frame)
        object.__setattr__(self, "covariance", cov)
        for name in ("params", "stderr", "extent"):
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))

    @property
    def kind(self) -> str:
        """``"plane"``, ``"cylinder"`` or ``"sphere"``."""
        return self.model.kind

    def stderr_mm_deg(self) -> dict[str, float]:
        """Standard errors for display: keys suffixed ``_deg`` or ``_mm``."""
        out = {}
        for name, value in self.stderr.items():
            if name.startswith("tilt"):
                out[name + "_deg"] = value / DEG
            else:
                out[name + "_mm"] = value / MM
        return out

    def grouped_stderr(self) -> dict[str, float]:
        """Group standard errors (axis angle, axis position, ...), see
        :func:`surfid.fit.grouped_stderr`."""
        return grouped_stderr(self.kind, self.covariance)


# --------------------------------------------------------------------------
# solver


def _lm(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    sigma_d: float,
    sigma_n: float,
    max_iterations: int,
    max_radius: float,
) -> tuple[Primitive, int]:
    """Levenberg–Marquardt on the local parametrisation; returns model, iterations."""
    kind = model.kind
    centre = np.sum(x * w[:, None], axis=0) / np.sum(w)
    sd2, sn2 = sigma_d * sigma_d, sigma_n * sigma_n
    lam = 1e-4
    frame = model.frame(centre)
    eq = normal_equations(model, frame, x, n, w)
    cost = eq.s_d / sd2 + eq.s_n / sn2
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 - count is returned
        h = eq.h_d / sd2 + eq.h_n / sn2
        g = eq.g_d / sd2 + eq.g_n / sn2
        diag = np.diag(h).copy()
        diag = np.maximum(diag, 1e-12 * max(float(diag.max()), 1e-300))
        accepted = False
        while lam < 1e12:
            try:
                delta = np.linalg.solve(h + lam * np.diag(diag), -g)
                cand = model_from_local(kind, delta, frame)
            except (np.linalg.LinAlgError, ValueError):
                lam *= 10.0
                continue
            s_d, s_n = cost_terms(cand, x, n, w)
            new_cost = s_d / sd2 + s_n / sn2
            if np.isfinite(new_cost) and new_cost <= cost:
                accepted = True
                break
            lam *= 10.0
        if not accepted:
            break
        step2 = float(delta @ h @ delta)
        decrease = cost - new_cost
        model, cost = cand, new_cost
        lam = max(lam * 0.1, 1e-12)
        if getattr(model, "radius", 0.0) > max_radius:
            raise FitError(
                f"{kind} refinement diverged: radius {model.radius:.4g} m exceeds "
                f"max_radius {max_radius:.4g} m (the data look flatter than a {kind})"
            )
        if step2 < 1e-10 or decrease <= 1e-12 * cost:
            break
        frame = model.frame(centre)
        eq = normal_equations(model, frame, x, n, w)
    return model, it


def _extent(model: Primitive, x: NDArray[np.float64], frame: NDArray[np.float64]) -> dict[str, float]:
    loc = to_frame(x, frame)
    if isinstance(model, Plane):
        return {"size_x": float(np.ptp(loc[:, 0])), "size_y": float(np.ptp(loc[:, 1]))}
    if isinstance(model, Cylinder):
        ang = np.sort(np.mod(np.arctan2(loc[:, 1], loc[:, 0]), 2.0 * np.pi))
        gaps = np.diff(np.concatenate([ang, [ang[0] + 2.0 * np.pi]]))
        return {"angle": float(2.0 * np.pi - gaps.max()), "length": float(np.ptp(loc[:, 2]))}
    cz = loc[:, 2] / np.sqrt(np.einsum("ij,ij->i", loc, loc))
    return {"half_angle": float(np.arccos(np.clip(cz.min(), -1.0, 1.0)))}


def _inverse(h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of a symmetric PSD matrix; inf rows/columns where singular."""
    k = h.shape[0]
    scale = np.sqrt(np.maximum(np.diag(h), 0.0))
    ok = scale > 0.0
    out = np.full((k, k), np.inf)
    if not np.any(ok):
        return out
    s = scale[ok]
    hn = h[np.ix_(ok, ok)] / np.outer(s, s)
    evals, evecs = np.linalg.eigh(hn)
    if evals.min() <= 1e-13 * evals.max():
        # null directions: leave the parameters that take part in them undetermined
        bad = np.any(np.abs(evecs[:, evals <= 1e-13 * evals.max()]) > 1e-6, axis=1)
        good = ~bad
        sub = np.full((s.size, s.size), np.inf)
        if np.any(good):
            sub[np.ix_(good, good)] = np.linalg.inv(hn[np.ix_(good, good)])
        inv = sub
    else:
        inv = (evecs / evals) @ evecs.T
    with np.errstate(invalid="ignore"):
        out[np.ix_(ok, ok)] = inv / np.outer(s, s)
    return out


def uncertainty(
    model: Primitive,
    frame: NDArray[np.float64],
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    sigma_d: float,
    sigma_n: float,
) -> tuple[NDArray[np.float64], tuple[str, ...]]:
    """Covariance (k, k) of the local parameters and the poorly determined names."""
    names = PARAM_NAMES[model.kind]
    k = len(names)
    eq = normal_equations(model, frame, x, n, w)
    sd2, sn2 = sigma_d**2, sigma_n**2
    h = eq.h_d / sd2 + eq.h_n / sn2
    dof = 3.0 * float(np.sum(w)) - k
    s2 = (eq.s_d / sd2 + eq.s_n / sn2) / dof if dof > 0 else np.inf
    cov = s2 * _inverse(h)
    var = np.diag(cov)
    with np.errstate(divide="ignore", invalid="ignore"):
        entangled = np.sqrt(var * np.diag(h) / s2)
        var_pos = np.diag(s2 * _inverse(eq.h_d / sd2))
        normals_only = np.sqrt(var_pos / var)
    poor = tuple(
        name
        for j, name in enumerate(names)
        if not np.isfinite(var[j])
        or entangled[j] > ENTANGLEMENT_LIMIT
        or not (normals_only[j] <= NORMALS_ONLY_LIMIT)
    )
    return cov, poor


def robust_bic(
    model: Primitive,
    points: ArrayLike,
    normals: ArrayLike,
    *,
    sigma_d: float,
    sigma_n: float,
    distance_threshold: float,
    angle_threshold: float,
    weights: ArrayLike | None = None,
) -> float:
    """Bayesian information criterion with a truncated (MSAC) likelihood.

    Each point costs ``d²/σ_d² + |n - n̂|²/σ_n²`` if it is an inlier of
    ``model`` (both thresholds) and the constant cost of a point at the
    thresholds otherwise; the total plus ``k ln(Σw)`` (k = parameter count) is
    returned. Models compared must use the same ``sigma_d`` and ``sigma_n``.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
    points, normals : array-like, shape (n, 3)
        Positions [m] and normals (normalised here).
    sigma_d : float
        Distance noise [m].
    sigma_n : float
        Normal noise per axis [rad].
    distance_threshold, angle_threshold : float
        Inlier thresholds [m], [rad].
    weights : array-like, shape (n,), optional

    Returns
    -------
    bic : float
        Lower is better.

    Examples
    --------
    >>> import numpy as np
    >>> from surfid.geometry import Plane
    >>> pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    >>> nrm = np.tile([0.0, 0.0, 1.0], (3, 1))
    >>> b = robust_bic(Plane(normal=[0, 0, 1], offset=0.0), pts, nrm, sigma_d=1e-3,
    ...                sigma_n=0.05, distance_threshold=4e-3, angle_threshold=0.2)
    >>> round(b, 6) == round(3 * np.log(3), 6)
    True
    """
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    d, cos = residuals(model, x, n)
    inl = (np.abs(d) <= td) & (cos >= math.cos(ta))
    chi2 = d * d / sigma_d**2 + (2.0 - 2.0 * cos) / sigma_n**2
    tau2 = (td / sigma_d) ** 2 + (2.0 - 2.0 * math.cos(ta)) / sigma_n**2
    cost = float(np.sum(w * np.where(inl, chi2, tau2)))
    return cost + model.n_params * math.log(max(float(np.sum(w)), 1.0))


# --------------------------------------------------------------------------
# public entry point


def refine(
    points: ArrayLike,
    normals: ArrayLike,
    model: Primitive,
    *,
    distance_threshold: float,
    angle_threshold: float,
    inliers: ArrayLike | None = None,
    sigma_d: float | None = None,
    sigma_n: float | None = None,
    weights: ArrayLike | None = None,
    reclassify: bool = True,
    max_iterations: int = 100,
    max_radius: float | None = None,
) -> SurfaceFit:
    """Refine ``model`` by geometric least squares on points and normals.

    Parameters
    ----------
    points : array-like, shape (n, 3)
        Probed positions [m].
    normals : array-like, shape (n, 3)
        Measured outward normals (normalised here).
    model : Plane, Cylinder or Sphere
        Initial model, e.g. ``ransac(...).model``.
    distance_threshold : float
        Inlier limit on the orthogonal distance [m].
    angle_threshold : float
        Inlier limit on the normal angle [rad].
    inliers : array-like of bool, shape (n,), optional
        Initial inliers; by default classified with the thresholds.
    sigma_d : float, optional
        Distance noise [m]; estimated from the residuals if None.
    sigma_n : float, optional
        Normal noise per tangent axis [rad]; estimated if None.
    weights : array-like, shape (n,), optional
        Non-negative per-point weights multiplying both residual terms.
    reclassify : bool, optional
        Re-select the inliers with the thresholds after each solve until the
        set is stable (default). If False the initial inliers are kept.
    max_iterations : int, optional
        Levenberg–Marquardt iterations per solve.
    max_radius : float, optional
        Give up (``FitError``) when a radius grows beyond this [m]; default
        100 times the diagonal of the inliers' bounding box.

    Returns
    -------
    fit : SurfaceFit

    Raises
    ------
    FitError
        Fewer inliers than twice the parameter count, or a diverging radius.

    Examples
    --------
    >>> import numpy as np
    >>> from surfid.geometry import Sphere
    >>> rng = np.random.default_rng(0)
    >>> u = rng.normal(size=(500, 3)); u[:, 2] = np.abs(u[:, 2])
    >>> u /= np.linalg.norm(u, axis=1, keepdims=True)
    >>> pts = 0.1 * u + rng.normal(0.0, 3e-4, u.shape)
    >>> fit = refine(pts, u, Sphere(center=[0.002, 0, 0], radius=0.09),
    ...              distance_threshold=0.012, angle_threshold=0.3)
    >>> round(fit.model.radius, 3), fit.n_inliers
    (0.1, 500)
    """
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    k = model.n_params
    if inliers is None:
        inl = classify(model, x, n, td, ta)
    else:
        inl = np.array(inliers, dtype=bool)
        if inl.shape != (x.shape[0],):
            raise ValueError(f"inliers: expected shape ({x.shape[0]},), got {inl.shape}")
    inl &= w > 0.0
    need = 2 * k
    if int(np.count_nonzero(inl)) < need:
        raise FitError(
            f"{model.kind} refinement: {int(np.count_nonzero(inl))} inliers of "
            f"{x.shape[0]} points, need at least {need}"
        )
    sd = td / 3.0 if sigma_d is None else float(sigma_d)
    sn = ta / 3.0 if sigma_n is None else float(sigma_n)
    if max_radius is None:
        span = np.ptp(x[inl], axis=0)
        max_radius = 100.0 * max(float(np.linalg.norm(span)), td)
    total_it = 0
    for outer in range(8):
        xi, ni, wi = x[inl], n[inl], w[inl]
        if outer == 0 and xi.shape[0] > _MAX_REFINE_POINTS:
            stride = int(math.ceil(xi.shape[0] / _MAX_REFINE_POINTS))
            model, it = _lm(model, xi[::stride], ni[::stride], wi[::stride], sd, sn,
                            max_iterations, max_radius)
            total_it += it
        model, it = _lm(model, xi, ni, wi, sd, sn, max_iterations, max_radius)
        total_it += it
        s_d, s_n = cost_terms(model, xi, ni, wi)
        sw = float(np.sum(wi))
        sd_new = math.sqrt(s_d / sw) if sigma_d is None else sd
        sn_new = math.sqrt(s_n / (2.0 * sw)) if sigma_n is None else sn
        sd_new, sn_new = max(sd_new, 1e-12), max(sn_new, 1e-12)
        stable_sigma = abs(sd_new / sd - 1.0) < 0.01 and abs(sn_new / sn - 1.0) < 0.01
        sd, sn = sd_new, sn_new
        new_inl = (classify(model, x, n, td, ta) & (w > 0.0)) if reclassify else inl
        if int(np.count_nonzero(new_inl)) < need:
            raise FitError(
                f"{model.kind} refinement: {int(np.count_nonzero(new_inl))} inliers "
                f"left of {x.shape[0]} points, need at least {need}"
            )
        same = bool(np.array_equal(new_inl, inl))
        inl = new_inl
        if same and stable_sigma:
            break
    xi, ni, wi = x[inl], n[inl], w[inl]
    frame = model.frame(np.sum(xi * wi[:, None], axis=0) / np.sum(wi))
    cov, poor = uncertainty(model, frame, xi, ni, wi, sd, sn)
    names = PARAM_NAMES[model.kind]
    d, cos = residuals(model, xi, ni)
    params = {key: (tuple(v) if isinstance(v, list) else v)
              for key, v in model.to_dict().items() if key != "kind"}
    return SurfaceFit(
        model=model,
        inliers=inl,
        n_inliers=int(np.count_nonzero(inl)),
        rms_m=float(np.sqrt(np.sum(wi * d * d) / np.sum(wi))),
        normal_rms_rad=float(np.sqrt(np.mean(np.arccos(np.clip(cos, -1.0, 1.0)) ** 2))),
        sigma_d=sd,
        sigma_n=sn,
        params=params,
        param_names=names,
        frame=frame,
        covariance=cov,
        stderr={name: float(np.sqrt(cov[j, j])) for j, name in enumerate(names)},
        poorly_determined=poor,
        extent=_extent(model, xi, frame),
        bic=robust_bic(model, x, n, sigma_d=sd, sigma_n=sn, distance_threshold=td,
                       angle_threshold=ta, weights=w),
        n_iterations=total_it,
    )
