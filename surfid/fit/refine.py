"""Geometric refinement of a surface model on points and normals.

:func:`refine` minimises, over the inliers,

.. math::

    \\sum_i w_i \\left[ \\frac{d_i(\\theta)^2}{\\sigma_d^2}
    + \\frac{\\lVert n_i - \\hat n(x_i; \\theta) \\rVert^2}{\\sigma_n^2} \\right]

where ``d_i`` is the true orthogonal distance [m] (not an algebraic or
squared-radius surrogate, which bias the radius) and ``n_i - n̂`` the deviation
of the measured unit normal from the model normal (two informative components
per point, each of standard deviation ``sigma_n`` [rad]). The problem is solved
by Levenberg-Marquardt on the minimal local parametrisation of
:mod:`surfid.fit.local` with analytic Jacobians, re-centring the frame after
every step. ``sigma_d`` and ``sigma_n`` are estimated from the residuals unless
given. The covariance of the local parameters is the inverse Gauss-Newton
matrix scaled by the residual variance. See ``docs/fitting.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FitError
from .bic import _bic_from_residuals, _data_extent
from .checks import _classify, check_inputs, check_thresholds
from .consistency import check_equations, order_tau, reconcile_normals
from .local import (
    PARAM_NAMES,
    NormalEquations,
    PlaneMoments,
    cost_terms,
    local_parameters,
    model_from_local,
    normal_equations,
    plane_cost,
    plane_equations,
    plane_moments,
    residuals,
)
from .primitives import Primitive
from .result import SurfaceFit, model_params
from .uncertainty import _extent, uncertainty

__all__ = ["refine", "refine_arrays"]

_MAX_REFINE_POINTS = 20_000  # first solve on a stride subsample above this


# --------------------------------------------------------------------------
# solver


def _lm(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    sigma_d: float,
    sigma_n: float,
    max_iterations: int,
    max_radius: float,
    moments: PlaneMoments | None = None,
) -> tuple[Primitive, int]:
    """Levenberg-Marquardt on the local parametrisation; returns model, iterations.

    Planes are solved on their weighted moments (one pass over the points,
    or none if ``moments`` is given).
    """
    kind = model.kind
    if kind == "plane":
        mom = plane_moments(x, n, w) if moments is None else moments
        centre = mom.centroid

        def equations(m: Primitive, f: NDArray[np.float64]) -> NormalEquations:
            return plane_equations(f, mom)

        def cost_of(m: Primitive) -> tuple[float, float]:
            return plane_cost(m, mom)  # type: ignore[arg-type]
    else:
        centre = _centroid(x, w)

        def equations(m: Primitive, f: NDArray[np.float64]) -> NormalEquations:
            return normal_equations(m, f, x, n, w)

        def cost_of(m: Primitive) -> tuple[float, float]:
            return cost_terms(m, x, n, w)

    sd2, sn2 = sigma_d * sigma_d, sigma_n * sigma_n
    lam = 1e-4
    frame = model.frame(centre)
    eq = equations(model, frame)
    cost = eq.s_d / sd2 + eq.s_n / sn2
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 - count is returned
        h = eq.h_d / sd2 + eq.h_n / sn2
        g = eq.g_d / sd2 + eq.g_n / sn2
        diag = np.diag(h).copy()
        diag = np.maximum(diag, 1e-12 * max(float(diag.max()), 1e-300))
        accepted = False
        theta0 = local_parameters(model, frame)
        while lam < 1e12:
            try:
                delta = np.linalg.solve(h + lam * np.diag(diag), -g)
                cand = model_from_local(kind, theta0 + delta, frame)
            except (np.linalg.LinAlgError, ValueError):
                lam *= 10.0
                continue
            s_d, s_n = cost_of(cand)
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
        eq = equations(model, frame)
    return model, it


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
    check_normals: bool | None = None,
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
        Levenberg-Marquardt iterations per solve.
    max_radius : float, optional
        Give up (``FitError``) when a radius grows beyond this [m]; default
        100 times the diagonal of the inliers' bounding box.
    check_normals : bool, optional
        Test the normals against the points at the optimum
        (:func:`surfid.fit.consistency.normals_consistency`) and, if they
        disagree, down-weight them and widen the covariance
        (:func:`~surfid.fit.consistency.reconcile_normals`); the outcome is
        ``fit.normals_check``. Default: when ``sigma_n`` is estimated (a given
        ``sigma_n`` is taken as vouched for, and refits with fixed noise,
        e.g. finite differences, must not switch).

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
    >>> from surfid.fit.primitives import Sphere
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
    if inliers is not None:
        inliers = np.array(inliers, dtype=bool)
        if inliers.shape != (x.shape[0],):
            raise ValueError(
                f"inliers: expected shape ({x.shape[0]},), got {inliers.shape}"
            )
    return refine_arrays(
        x,
        n,
        w,
        model,
        td,
        ta,
        inliers=inliers,
        sigma_d=sigma_d,
        sigma_n=sigma_n,
        reclassify=reclassify,
        max_iterations=max_iterations,
        max_radius=max_radius,
        check_normals=check_normals,
    )


def _centroid(x: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.einsum("ij,i->j", x, w) / float(np.sum(w))


def _too_few(kind: str, have: int, total: int, need: int) -> FitError:
    return FitError(
        f"{kind} refinement: {have} inliers of {total} points, need at least {need}"
    )


def _solve_loop(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    inl: NDArray[np.bool_],
    *,
    td: float,
    ta: float,
    sd: float,
    sn: float,
    fixed: tuple[bool, bool],
    reclassify: bool,
    max_iterations: int,
    max_radius: float,
) -> tuple[Primitive, NDArray[np.bool_], float, float, int, PlaneMoments | None]:
    """Alternate solve, noise estimation and inlier selection until stable.

    For planes also returns the moments of the final inliers (or None when
    the loop stopped on the iteration limit with a changed set). ``fixed``: whether
    ``sd`` and ``sn`` are given (kept) rather than estimated."""
    fixed_d, fixed_n = fixed
    need = 2 * model.n_params
    total_it = 0
    mom = None
    plane = model.kind == "plane"
    for _ in range(8):
        if plane:  # moments with the outliers weighted 0: no copies
            wi = w * inl
            mom = plane_moments(x, n, wi)
            model, it = _lm(
                model, x, n, wi, sigma_d=sd, sigma_n=sn, max_iterations=max_iterations,
                max_radius=max_radius, moments=mom,
            )
            s_d, s_n = plane_cost(model, mom)  # type: ignore[arg-type]
        else:
            xi, ni, wi = x[inl], n[inl], w[inl]
            model, it = _lm(model, xi, ni, wi, sigma_d=sd, sigma_n=sn,
                            max_iterations=max_iterations, max_radius=max_radius)
            s_d, s_n = cost_terms(model, xi, ni, wi)
        total_it += it
        sw = float(np.sum(wi))
        sd_new = sd if fixed_d else math.sqrt(max(s_d / sw, 1e-24))
        sn_new = sn if fixed_n else math.sqrt(max(s_n / (2.0 * sw), 1e-24))
        stable = abs(sd_new / sd - 1.0) < 0.01 and abs(sn_new / sn - 1.0) < 0.01
        sd, sn = sd_new, sn_new
        new_inl = (_classify(model, x, n, td, ta) & (w > 0.0)) if reclassify else inl
        if int(np.count_nonzero(new_inl)) < need:
            raise _too_few(model.kind, int(np.count_nonzero(new_inl)), x.shape[0], need)
        same = bool(np.array_equal(new_inl, inl))
        inl = new_inl
        if same and stable:
            break
    else:
        mom = None  # the last moments belong to an older inlier set
    return model, inl, sd, sn, total_it, mom


def refine_arrays(
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    model: Primitive,
    td: float,
    ta: float,
    *,
    inliers: NDArray[np.bool_] | None = None,
    sigma_d: float | None = None,
    sigma_n: float | None = None,
    reclassify: bool = True,
    max_iterations: int = 100,
    max_radius: float | None = None,
    check_normals: bool | None = None,
) -> SurfaceFit:
    """:func:`refine` on validated arrays (unit normals, weights (n,))."""
    k = model.n_params
    inl = _classify(model, x, n, td, ta) if inliers is None else inliers.copy()
    inl &= w > 0.0
    need = 2 * k
    if int(np.count_nonzero(inl)) < need:
        raise _too_few(model.kind, int(np.count_nonzero(inl)), x.shape[0], need)
    sd = td / 3.0 if sigma_d is None else float(sigma_d)
    sn = ta / 3.0 if sigma_n is None else float(sigma_n)
    if max_radius is None:
        step = max(1, x.shape[0] // 4096)
        probe = x[::step][inl[::step]]
        if probe.shape[0] < 2:
            probe = x[inl]
        span = probe.max(axis=0) - probe.min(axis=0)
        max_radius = 100.0 * max(float(np.linalg.norm(span)), td)
    n_inl = int(np.count_nonzero(inl))
    fixed = (sigma_d is not None, sigma_n is not None)
    total_it = 0
    eq = None
    last_moments = None
    if n_inl > _MAX_REFINE_POINTS and model.kind != "plane":
        # converge on a stride subsample, then Gauss-Newton on all inliers
        # (planes need no subsample: their solver works on moments)
        stride = math.ceil(n_inl / _MAX_REFINE_POINTS)
        sub = slice(None, None, stride)
        model, _, sd, sn, total_it, _ = _solve_loop(
            model, x[sub], n[sub], w[sub], inl[sub], td=td, ta=ta, sd=sd, sn=sn,
            fixed=fixed, reclassify=reclassify, max_iterations=max_iterations,
            max_radius=max_radius,
        )
        if reclassify:
            inl = _classify(model, x, n, td, ta) & (w > 0.0)
        if int(np.count_nonzero(inl)) < need:
            raise _too_few(model.kind, int(np.count_nonzero(inl)), x.shape[0], need)
        xi, ni, wi = x[inl], n[inl], w[inl]
        centre = _centroid(xi, wi)
        model, eq, it = _gauss_newton(model, xi, ni, wi, centre=centre, sd=sd, sn=sn,
                                     fixed=fixed)
        total_it += it
        sw = float(np.sum(wi))
        if sigma_d is None:
            sd = max(math.sqrt(eq.s_d / sw), 1e-12)
        if sigma_n is None:
            sn = max(math.sqrt(eq.s_n / (2.0 * sw)), 1e-12)
    else:
        model, inl, sd, sn, total_it, last_moments = _solve_loop(
            model, x, n, w, inl, td=td, ta=ta, sd=sd, sn=sn, fixed=fixed,
            reclassify=reclassify, max_iterations=max_iterations, max_radius=max_radius,
        )
    if int(np.count_nonzero(inl)) < need:
        raise _too_few(model.kind, int(np.count_nonzero(inl)), x.shape[0], need)
    wm = w * inl  # inliers' weights, 0 elsewhere
    sw = float(np.sum(wm))
    if eq is None:
        centre = np.einsum("ij,i->j", x, wm) / sw
    frame = model.frame(centre)
    if eq is None:
        if model.kind == "plane":
            mom = plane_moments(x, n, wm) if last_moments is None else last_moments
            eq = plane_equations(frame, mom)
        else:
            eq = normal_equations(model, frame, x[inl], n[inl], w[inl])
    cov, poor = uncertainty(model.kind, eq, sw, sd, sn)
    d_all, cos_all = residuals(model, x, n)
    check = None
    if (sigma_n is None) if check_normals is None else check_normals:
        check = check_equations(eq, sd, sn, tau=order_tau(d_all[inl]))
        if check.flagged:
            model, frame, cov, check = reconcile_normals(
                model, x[inl], n[inl], w[inl], sd, sn, check, cov)
            d_all, cos_all = residuals(model, x, n)
    names = PARAM_NAMES[model.kind]
    params = model_params(model)
    angles = np.arccos(np.clip(cos_all[inl], -1.0, 1.0))
    return SurfaceFit(
        model=model,
        inliers=inl,
        n_inliers=int(np.count_nonzero(inl)),
        rms_m=float(np.sqrt(np.sum(wm * d_all * d_all) / sw)),
        normal_rms_rad=float(np.sqrt(np.mean(angles * angles))),
        sigma_d=sd,
        sigma_n=sn,
        params=params,
        param_names=names,
        frame=frame,
        covariance=cov,
        stderr={name: float(np.sqrt(cov[j, j])) for j, name in enumerate(names)},
        poorly_determined=poor,
        extent=_extent(model, x, inl, frame),
        bic=_bic_from_residuals(
            model.n_params, d_all, cos_all, w, sigma_d=sd, sigma_n=sn, td=td, ta=ta,
            extent=_data_extent(x),
        ),
        n_iterations=total_it,
        normals_check=check,
    )


def _gauss_newton(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    centre: NDArray[np.float64],
    sd: float,
    sn: float,
    fixed: tuple[bool, bool],
    max_steps: int = 4,
) -> tuple[Primitive, NormalEquations, int]:
    """Polish a nearly optimal model: Gauss-Newton steps until the step is
    below 1 % of a standard error; returns the normal equations at the
    result (frame ``model.frame(centre)``). ``sd``/``sn`` are re-estimated
    between steps unless ``fixed``."""
    frame = model.frame(centre)
    eq = normal_equations(model, frame, x, n, w)
    sw = float(np.sum(w))
    it = 0
    for it in range(1, max_steps + 1):  # noqa: B007 - count is returned
        if not fixed[0]:
            sd = max(math.sqrt(eq.s_d / sw), 1e-12)
        if not fixed[1]:
            sn = max(math.sqrt(eq.s_n / (2.0 * sw)), 1e-12)
        h = eq.h_d / sd**2 + eq.h_n / sn**2
        g = eq.g_d / sd**2 + eq.g_n / sn**2
        try:
            delta = np.linalg.solve(h, -g)
            cand = model_from_local(
                model.kind, local_parameters(model, frame) + delta, frame
            )
        except (np.linalg.LinAlgError, ValueError):
            break
        if float(delta @ h @ delta) < 1e-4:
            break
        cand_frame = cand.frame(centre)
        cand_eq = normal_equations(cand, cand_frame, x, n, w)
        if cand_eq.s_d / sd**2 + cand_eq.s_n / sn**2 > eq.s_d / sd**2 + eq.s_n / sn**2:
            break
        model, frame, eq = cand, cand_frame, cand_eq
    return model, eq, it
