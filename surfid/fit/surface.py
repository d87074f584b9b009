"""Fit one point set: each kind by RANSAC and refinement, and the choice among them.

- :func:`fit_plane`, :func:`fit_cylinder`, :func:`fit_sphere`: RANSAC with
  normals followed by :func:`~surfid.fit.refine.refine`.
- :func:`select_model`: the lowest robust BIC computed with common noise
  levels (so a flat board is a plane, not a cylinder of huge radius),
  provided a curved winner's departure from the simpler kind clearly exceeds
  the systematic floor (:mod:`surfid.fit.floor`); a bowed real plane is a
  plane "flat to X mm", with its :class:`~surfid.fit.result.Flatness`.
- :func:`fit_surface`: fits each requested kind and selects.

Random streams: an int or Generator ``rng`` is split with
``Generator.spawn`` into one child per kind in :data:`surfid.fit.primitives.KINDS`,
so a kind's result does not depend on which other kinds are requested.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FitError
from .bic import _robust_bic
from .checks import check_inputs, check_thresholds
from .floor import (
    SAGITTA_SIGMA,
    _axial_sagitta,
    _check_floor_args,
    _replacement_fits,
    curvature_beyond_floor,
    sagitta,
    systematic_floor,
)
from .primitives import KINDS, Plane
from .ransac import ransac_arrays
from .refine import refine_arrays
from .result import SurfaceFit, flatness_of

__all__ = [
    "fit_cylinder",
    "fit_plane",
    "fit_sphere",
    "fit_surface",
    "select_model",
    "with_flatness",
]


def _fit_kind(
    kind: str,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    distance_threshold: float,
    angle_threshold: float,
    rng: np.random.Generator | int | None,
    sigma_d: float | None,
    sigma_n: float | None,
    max_trials: int,
    min_inliers: int | None,
) -> SurfaceFit:
    res = ransac_arrays(
        x,
        n,
        w,
        kind,
        distance_threshold,
        angle_threshold,
        max_trials=max_trials,
        rng=rng,
        min_inliers=min_inliers,
    )
    fit = refine_arrays(
        x,
        n,
        w,
        res.model,
        distance_threshold,
        angle_threshold,
        inliers=res.inliers,
        sigma_d=sigma_d,
        sigma_n=sigma_n,
    )
    return with_flatness(fit, x)


def with_flatness(fit: SurfaceFit, points: ArrayLike, **rejected) -> SurfaceFit:
    """A plane fit with its :class:`~surfid.fit.result.Flatness` over its inliers.

    Other kinds are returned unchanged. ``points`` (n, 3) [m] are those the
    fit's ``inliers`` mask indexes; ``rejected`` (``rejected_kind``,
    ``rejected_radius``, ``rejected_sagitta``, ``floor``) defaults to what
    ``fit.flatness`` already carries.
    """
    x = np.asarray(points, dtype=np.float64)
    if not isinstance(fit.model, Plane):
        return fit
    old = fit.flatness
    if not rejected and old is not None:
        rejected = {
            "rejected_kind": old.rejected_kind,
            "rejected_radius": old.rejected_radius,
            "rejected_sagitta": old.rejected_sagitta,
            "floor": old.floor,
        }
    flat = flatness_of(fit.model, x[np.asarray(fit.inliers, bool)], **rejected)
    return dataclasses.replace(fit, flatness=flat)



_WRAPPER_DOC = """Fit a {kind} with RANSAC on points and normals, then refine it.

    Parameters
    ----------
    points : array-like, shape (n, 3)
        Positions [m].
    normals : array-like, shape (n, 3)
        Outward normals (normalised here).
    distance_threshold : float
        Inlier limit on the orthogonal distance [m].
    angle_threshold : float
        Inlier limit on the normal angle [rad].
    rng : numpy.random.Generator, int or None, optional
        Random source for RANSAC.
    weights : array-like, shape (n,), optional
        Non-negative per-point weights.
    sigma_d, sigma_n : float, optional
        Noise levels [m], [rad per axis]; estimated from residuals if None.
    max_trials : int, optional
        RANSAC sample limit.
    min_inliers : int, optional
        Fewest inliers accepted.

    Returns
    -------
    fit : SurfaceFit
        For a plane, ``fit.flatness`` holds the peak-to-valley and RMS of the
        inliers' residuals.

    Raises
    ------
    FitError
        Too few points or inliers.
    """


def _wrapper(kind: str):
    def fit(
        points: ArrayLike,
        normals: ArrayLike,
        *,
        distance_threshold: float,
        angle_threshold: float,
        rng: np.random.Generator | int | None = None,
        weights: ArrayLike | None = None,
        sigma_d: float | None = None,
        sigma_n: float | None = None,
        max_trials: int = 2000,
        min_inliers: int | None = None,
    ) -> SurfaceFit:
        x, n, w = check_inputs(points, normals, weights)
        td, ta = check_thresholds(distance_threshold, angle_threshold)
        return _fit_kind(
            kind,
            x,
            n,
            w,
            distance_threshold=td,
            angle_threshold=ta,
            rng=rng,
            sigma_d=sigma_d,
            sigma_n=sigma_n,
            max_trials=max_trials,
            min_inliers=min_inliers,
        )

    fit.__name__ = fit.__qualname__ = f"fit_{kind}"
    fit.__doc__ = _WRAPPER_DOC.format(kind=kind)
    fit.__module__ = __name__
    return fit


fit_plane = _wrapper("plane")
fit_cylinder = _wrapper("cylinder")
fit_sphere = _wrapper("sphere")


def _plane_through(
    curved: SurfaceFit, x: NDArray[np.float64], n: NDArray[np.float64]
) -> Plane:
    """Least-squares plane of a fit's inliers, its normal along their mean normal."""
    inl = np.asarray(curved.inliers, bool)
    pts, nrm = x[inl], n[inl]
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    normal = vt[-1]
    if float(normal @ nrm.mean(axis=0)) < 0.0:
        normal = -normal
    return Plane(normal=normal, offset=float(normal @ c))


def _refit_as(
    curved: SurfaceFit,
    start,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    td: float,
    ta: float,
    widen_d: float,
    widen_a: float,
) -> SurfaceFit | None:
    """The simpler kind refitted on the points a rejected curved fit explained.

    The inlier thresholds are widened by the curvature given up (its sagitta,
    and the turn of its normals), so the bow that was judged systematic stays
    in the surface instead of splitting it. None if the refit fails.
    """
    try:
        return refine_arrays(
            x, n, w, start, td + widen_d, min(ta + widen_a, 0.5 * math.pi),
            inliers=np.asarray(curved.inliers, bool),
        )
    except (FitError, ValueError):
        return None



def select_model(
    fits: Sequence[SurfaceFit],
    points: ArrayLike,
    normals: ArrayLike,
    *,
    distance_threshold: float,
    angle_threshold: float,
    weights: ArrayLike | None = None,
    flatness_tolerance: float | None = None,
    flatness_relative: float | None = None,
    max_radius: float | None = None,
    kinds: Sequence[str] | None = None,
) -> tuple[SurfaceFit, dict[str, float]]:
    """Choose among candidate fits of the same points by robust BIC and the floor.

    All candidates are scored by :func:`~surfid.fit.refine.robust_bic` with
    the same noise levels, the smallest ``sigma_d`` and ``sigma_n`` among them
    (the best-fitting model's), so that extra parameters must buy a real drop
    in the residuals (at least ``ln n`` per parameter). A curved winner must
    then also depart from the simpler kind by more than the measuring
    system's systematic floor (:func:`systematic_floor` over the probed
    chord), by :data:`SAGITTA_SIGMA` standard errors
    (:func:`curvature_beyond_floor`), and have ``R <= max_radius``:

    - a sphere against a cylinder: its sagitta along the cylinder's axis,
      over the extent of its points along that axis (a slightly barrelled
      drum stays a cylinder);
    - a cylinder or sphere against a plane: its sagitta over the probed
      chord (:func:`sagitta`).

    A winner that fails is replaced by the simpler kind, refitted on its
    points with the thresholds widened by the curvature given up. A plane
    result carries its :class:`~surfid.fit.result.Flatness`: peak-to-valley
    and RMS of its inliers' residuals and the best curved alternative
    (radius, sagitta, floor).

    Parameters
    ----------
    fits : sequence of SurfaceFit
        Candidates (at most one per kind), fitted to ``points``.
    points, normals : array-like, shape (n, 3)
    distance_threshold, angle_threshold : float
        Inlier thresholds [m], [rad].
    weights : array-like, shape (n,), optional
    flatness_tolerance : float or None, optional
        Absolute systematic floor [m] (the measuring system's accuracy); given
        alone it is the floor whatever the chord. 0: no floor (statistics
        only). See :func:`systematic_floor`.
    flatness_relative : float or None, optional
        Relative floor (fraction of the probed chord); None: none stated
        (1 % of the chord when ``flatness_tolerance`` is None too).
    max_radius : float or None, optional
        Largest radius [m] a curved kind may have; None: no limit.
    kinds : sequence of str, optional
        Kinds the result may be (default: those of ``fits``); a plane not
        among ``fits`` but in ``kinds`` is made from a rejected curved fit's
        points.

    Returns
    -------
    best : SurfaceFit
        The winner, with ``bic`` replaced by the common-noise value.
    bics : dict of str to float
        Common-noise BIC of each candidate kind (of the replacement, for a
        kind that replaced a rejected winner).
    """
    if not fits:
        raise FitError("model selection: no candidate fits")
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    r_max = _check_floor_args(flatness_tolerance, flatness_relative, max_radius)
    allowed = set(kinds) if kinds is not None else {f.kind for f in fits}
    sd = min(f.sigma_d for f in fits)
    sn = min(f.sigma_n for f in fits)
    noise = {"sigma_d": sd, "sigma_n": sn, "td": td, "ta": ta}  # common to all candidates
    bics = {f.kind: _robust_bic(f.model, x, n, w, **noise) for f in fits}
    by_kind = {f.kind: f for f in fits}
    best = min(fits, key=lambda f: bics[f.kind])

    def floor(extent: float) -> float:
        return systematic_floor(extent, flatness_tolerance, flatness_relative)

    rejected: dict[str, float | str] = {}
    if best.kind == "sphere" and "cylinder" in by_kind:
        cyl = by_kind["cylinder"]
        s_ax, length = _axial_sagitta(best, cyl.model, x)
        radius = float(best.model.radius)
        keep = radius <= r_max and curvature_beyond_floor(
            s_ax, radius, float(best.stderr.get("radius", math.inf)), floor(length),
            SAGITTA_SIGMA)
        if not keep:
            half = math.asin(min(0.5 * length / radius, 1.0))
            cand = _refit_as(best, cyl.model, x, n, w, td=td, ta=ta, widen_d=s_ax,
                             widen_a=half)
            if cand is not None and _replacement_fits(
                cand, x, td=td, floor=floor(length), sagitta_m=s_ax, radius=radius,
                radius_stderr=float(best.stderr.get("radius", math.inf)), z=SAGITTA_SIGMA
            ):
                best = cand
                bics["cylinder"] = _robust_bic(cand.model, x, n, w, **noise)
    if best.kind != "plane" and "plane" in allowed:
        s_c, chord = sagitta(best)
        radius = float(best.model.radius)
        keep = radius <= r_max and curvature_beyond_floor(
            s_c, radius, float(best.stderr.get("radius", math.inf)), floor(chord),
            SAGITTA_SIGMA)
        if not keep:
            half = math.asin(min(0.5 * chord / radius, 1.0))
            start = (
                by_kind["plane"].model
                if "plane" in by_kind
                else _plane_through(best, x, n)
            )
            cand = _refit_as(best, start, x, n, w, td=td, ta=ta, widen_d=s_c, widen_a=half)
            if cand is not None and _replacement_fits(
                cand, x, td=td, floor=floor(chord), sagitta_m=s_c, radius=radius,
                radius_stderr=float(best.stderr.get("radius", math.inf)), z=SAGITTA_SIGMA
            ):
                rejected = {"rejected_kind": best.kind, "rejected_radius": radius,
                            "rejected_sagitta": s_c, "floor": floor(chord)}
                best = cand
                bics["plane"] = _robust_bic(cand.model, x, n, w, **noise)
    if best.kind == "plane":
        if not rejected:
            curved = [f for f in fits if f.kind != "plane"]
            if curved:
                alt = min(curved, key=lambda f: bics[f.kind])
                s_c, chord = sagitta(alt)
                rejected = {"rejected_kind": alt.kind,
                            "rejected_radius": float(alt.model.radius),
                            "rejected_sagitta": s_c, "floor": floor(chord)}
        best = with_flatness(best, x, **rejected)
    return dataclasses.replace(best, bic=bics[best.kind]), bics



def _children(
    rng: np.random.Generator | int | None, count: int
) -> list[np.random.Generator]:
    return np.random.default_rng(rng).spawn(count)


def fit_surface(
    points: ArrayLike,
    normals: ArrayLike,
    kinds: Sequence[str] = KINDS,
    *,
    distance_threshold: float,
    angle_threshold: float,
    rng: np.random.Generator | int | None = None,
    weights: ArrayLike | None = None,
    sigma_d: float | None = None,
    sigma_n: float | None = None,
    max_trials: int = 2000,
    min_inliers: int | None = None,
    flatness_tolerance: float | None = None,
    flatness_relative: float | None = None,
    max_radius: float | None = None,
) -> SurfaceFit:
    """Fit each kind in ``kinds`` and return the one chosen by :func:`select_model`.

    Kinds that cannot be fitted (``FitError``: e.g. a cylinder on flat data,
    whose samples are all degenerate or whose radius diverges) are skipped.
    The lowest robust BIC wins, unless it is a curved kind whose departure
    from the simpler kind does not clearly exceed the systematic floor
    (:func:`systematic_floor` over the chord, see ``docs/fitting.md``): then
    the simpler kind is returned, and a plane carries its flatness and the
    curvature it rejected (``fit.flatness``).

    Parameters
    ----------
    points : array-like, shape (n, 3)
        Positions [m].
    normals : array-like, shape (n, 3)
        Outward normals.
    kinds : sequence of {"plane", "cylinder", "sphere"}, optional
        Candidate kinds.
    distance_threshold, angle_threshold : float
        Inlier thresholds [m], [rad].
    rng : numpy.random.Generator, int or None, optional
        Random source (split per kind).
    weights : array-like, shape (n,), optional
    sigma_d, sigma_n : float, optional
        Noise levels; estimated if None.
    max_trials : int, optional
    min_inliers : int, optional
    flatness_tolerance : float or None, optional
        Absolute systematic floor [m], the accuracy of the measuring system;
        stated alone it is the floor whatever the chord; 0: no floor.
    flatness_relative : float or None, optional
        Relative floor, a fraction of the probed chord; None (default): none
        stated. With neither stated the floor is :data:`FLATNESS_RELATIVE`
        (1 %) of the chord; with both, the smaller (:func:`systematic_floor`).
    max_radius : float or None, optional
        Largest radius [m] a cylinder or sphere may have to be chosen; None:
        no limit.

    Returns
    -------
    fit : SurfaceFit

    Raises
    ------
    FitError
        If no kind could be fitted; the message lists each kind's failure.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(3)
    >>> xy = rng.uniform(-0.1, 0.1, (400, 2))
    >>> pts = np.column_stack([xy, rng.normal(0.0, 3e-4, 400)])
    >>> nrm = np.tile([0.0, 0.0, 1.0], (400, 1)) + rng.normal(0.0, 0.05, (400, 3))
    >>> fit = fit_surface(pts, nrm, distance_threshold=1.2e-3,
    ...                   angle_threshold=np.radians(12), rng=0)
    >>> fit.kind
    'plane'
    """
    unknown = [k for k in kinds if k not in KINDS]
    if unknown or not kinds:
        raise ValueError(
            f"kinds: expected a non-empty subset of {list(KINDS)}, got {list(kinds)}"
        )
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    _check_floor_args(flatness_tolerance, flatness_relative, max_radius)
    streams = dict(zip(KINDS, _children(rng, len(KINDS)), strict=True))
    fits, failures = [], []
    for kind in dict.fromkeys(kinds):
        try:
            fits.append(
                _fit_kind(
                    kind,
                    x,
                    n,
                    w,
                    distance_threshold=td,
                    angle_threshold=ta,
                    rng=streams[kind],
                    sigma_d=sigma_d,
                    sigma_n=sigma_n,
                    max_trials=max_trials,
                    min_inliers=min_inliers,
                )
            )
        except FitError as err:
            failures.append(f"{kind}: {err}")
    if not fits:
        raise FitError("no surface could be fitted; " + "; ".join(failures))
    best, _ = select_model(
        fits,
        x,
        n,
        distance_threshold=td,
        angle_threshold=ta,
        weights=w,
        flatness_tolerance=flatness_tolerance,
        flatness_relative=flatness_relative,
        max_radius=max_radius,
        kinds=kinds,
    )
    return best
