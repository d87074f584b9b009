"""Fit, choose between kinds, and extract several surfaces from one point set.

- :func:`fit_plane`, :func:`fit_cylinder`, :func:`fit_sphere`: RANSAC with
  normals followed by :func:`~surfid.fit.refine.refine`.
- :func:`fit_surface`: fits each requested kind and keeps the one with the
  lowest robust BIC computed with common noise levels (so a flat board is a
  plane, not a cylinder of huge radius), provided a curved winner's departure
  from the simpler kind (its sagitta over the probed extent) clearly exceeds
  the systematic floor (:func:`systematic_floor`): a bowed real plane is a
  plane "flat to X mm", with its :class:`~surfid.fit.result.Flatness`.
- :func:`extract_surfaces`: sequential extraction; each accepted surface is
  the largest spatially connected part of the winner's inliers (connected
  components of a :class:`scipy.spatial.cKDTree` radius graph), refitted, then
  removed. Every early stop is described by an :class:`ExtractionNote`.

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
from .local import residuals
from .primitives import KINDS, Cylinder, Plane, Sphere
from .ransac import ransac_arrays
from .refine import refine_arrays
from .result import (
    SurfaceFit,
    _robust_bic,
    check_inputs,
    check_thresholds,
    flatness_of,
)

__all__ = [
    "FLATNESS_RELATIVE",
    "SAGITTA_SIGMA",
    "ExtractionNote",
    "curvature_beyond_floor",
    "extract_surfaces",
    "fit_cylinder",
    "fit_plane",
    "fit_sphere",
    "fit_surface",
    "sagitta",
    "select_model",
    "systematic_floor",
    "with_flatness",
]

FLATNESS_RELATIVE = 0.01
"""Default relative systematic floor: a smooth distortion of the measuring system
is taken to bow a flat patch by at most 1 % of its extent (a sagitta of 1 % of
the chord is a circular arc whose normal turns by 4.6°). See
:func:`systematic_floor` and ``docs/fitting.md``."""

SAGITTA_SIGMA = 3.0
"""Standard errors by which a curved kind's sagitta must exceed the systematic
floor in :func:`select_model` (one-sided 0.13 %; the BIC has already judged the
curvature against zero)."""


FAR_BEYOND = 2.0
"""A simpler kind replacing a rejected curved fit is refused when the
peak-to-valley of its inliers' distances exceeds this factor times the most a
surface within the floor can show, ``2 (distance_threshold + floor + z
stderr(sagitta))`` (see :func:`_replacement_fits`)."""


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


def systematic_floor(
    extent: float,
    flatness_tolerance: float | None = None,
    flatness_relative: float | None = None,
) -> float:
    """Largest sagitta [m] the measuring system can put on a flat patch.

    Which terms apply depends on what the caller stated:

    - neither (both defaults): ``FLATNESS_RELATIVE * extent`` (1 % of the
      chord, scale-free);
    - ``flatness_tolerance`` only: that tolerance, **the** floor in absolute
      terms whatever the extent (a caller who states an accuracy means it);
    - ``flatness_relative`` only: ``flatness_relative * extent``;
    - both: ``min(flatness_tolerance, flatness_relative * extent)``, the
      physical model of a robot description's ``[accuracy]``: a smooth
      distortion (kinematic errors, sensor distortion, slow controller
      errors) bows a short patch less than a long one, by at most
      ``flatness_relative`` of its extent, and the stated accuracy bounds the
      error anywhere.

    Parameters
    ----------
    extent : float
        Chord of the probed patch along the curvature [m].
    flatness_tolerance : float or None, optional
        Absolute floor [m]; None: none stated. 0 switches the floor off.
    flatness_relative : float or None, optional
        Relative floor (fraction of the extent); None: none stated
        (:data:`FLATNESS_RELATIVE`, 1 %, when no tolerance is stated either).

    Returns
    -------
    floor : float
        [m]

    Examples
    --------
    >>> systematic_floor(1.08)            # default: 1 % of 1.08 m
    0.0108
    >>> systematic_floor(1.08, 1e-3)      # a stated 1 mm is the floor
    0.001
    >>> systematic_floor(0.6, 20e-3)      # ... also above 1 % of the chord
    0.02
    >>> round(systematic_floor(0.04, 1e-3, 0.01), 6)  # [accuracy]: 1 % of 40 mm
    0.0004
    """
    ext = max(float(extent), 0.0)
    if flatness_relative is None:
        if flatness_tolerance is None:
            return float(FLATNESS_RELATIVE * ext)
        return float(flatness_tolerance)
    tol = math.inf if flatness_tolerance is None else float(flatness_tolerance)
    return float(min(tol, float(flatness_relative) * ext))


def _check_floor_args(
    flatness_tolerance: float | None,
    flatness_relative: float | None,
    max_radius: float | None,
) -> float:
    if flatness_tolerance is not None and not (float(flatness_tolerance) >= 0.0):
        raise ValueError(
            "flatness_tolerance: expected a value >= 0 [m] or None, got "
            f"{flatness_tolerance!r}"
        )
    rel = 0.0 if flatness_relative is None else float(flatness_relative)
    if not (math.isfinite(rel) and rel >= 0.0):
        raise ValueError(
            "flatness_relative: expected a finite value >= 0, got "
            f"{flatness_relative!r}"
        )
    r_max = math.inf if max_radius is None else float(max_radius)
    if not r_max > 0.0:
        raise ValueError(
            f"max_radius: expected a value > 0 [m] or None, got {max_radius!r}"
        )
    return r_max


def sagitta(fit: SurfaceFit) -> tuple[float, float]:
    """Sagitta and chord [m] of a curved fit over its probed extent.

    How far the fitted surface departs from flat across its inliers:
    cylinder ``R (1 - cos(phi / 2))`` over the chord ``2 R sin(phi / 2)``
    with phi the probed angle about the axis (at most pi); sphere
    ``R (1 - cos a)`` over ``2 R sin a`` with a the cap's half-angle (at most
    pi / 2). For a shallow arc both are ``chord² / (8 R)``, the
    peak-to-valley of the best plane through the curved surface. A plane
    gives (0, nan).

    Examples
    --------
    A 400 mm drum probed over 44° (300 mm chord) departs 29 mm from flat:

    >>> from surfid.fit import fit_cylinder
    >>> import numpy as np
    >>> t = np.radians(np.linspace(-22, 22, 400))
    >>> z = np.tile(np.linspace(0, 0.1, 10), 40)
    >>> nrm = np.column_stack([np.zeros(400), np.sin(t), np.cos(t)])
    >>> pts = 0.4 * nrm + np.column_stack([z, np.zeros((400, 2))])
    >>> f = fit_cylinder(pts, nrm, distance_threshold=1e-3, angle_threshold=0.1, rng=0)
    >>> [round(v * 1e3) for v in sagitta(f)]  # 0.4 (1 - cos 22°), 0.8 sin 22°
    [29, 300]
    """
    model = fit.model
    if isinstance(model, Cylinder):
        half = 0.5 * min(float(fit.extent.get("angle", 0.0)), math.pi)
    elif isinstance(model, Sphere):
        half = min(float(fit.extent.get("half_angle", 0.0)), 0.5 * math.pi)
    else:
        return 0.0, math.nan
    r = float(model.radius)
    return r * (1.0 - math.cos(half)), 2.0 * r * math.sin(half)


def _axial_sagitta(
    sphere: SurfaceFit, cylinder: Cylinder, x: NDArray[np.float64]
) -> tuple[float, float]:
    """Sagitta and length [m] of a sphere along a cylinder's axis, over the
    sphere's inliers: the curvature the sphere has and the cylinder has not."""
    pts = x[np.asarray(sphere.inliers, bool)]
    if pts.shape[0] == 0:
        return 0.0, 0.0
    length = float(np.ptp((pts - cylinder.axis_point) @ cylinder.axis_direction))
    r = float(sphere.model.radius)
    half = 0.5 * min(length, 2.0 * r)
    return r - math.sqrt(max(r * r - half * half, 0.0)), length


def curvature_beyond_floor(
    sagitta_m: float, radius: float, radius_stderr: float, floor: float, z: float
) -> bool:
    """Whether a sagitta clearly exceeds the systematic floor.

    ``sagitta - floor > z * stderr(sagitta)``, with ``stderr(sagitta) =
    sagitta * stderr(R) / R`` (the sagitta over a fixed chord goes as 1/R).
    The floor bounds what the measuring system can do to a flat surface; the
    z standard errors keep the noise from pushing a surface bowed just up to
    the floor over it. With a zero floor it is the test
    ``R > z * stderr(R)``.

    Examples
    --------
    >>> curvature_beyond_floor(7.3e-3, 19.9, 0.1, 10.8e-3, 3.0)   # bowed plane
    False
    >>> curvature_beyond_floor(29e-3, 0.4, 1e-3, 1e-3, 5.0)       # a drum
    True
    """
    if not (math.isfinite(sagitta_m) and math.isfinite(radius) and radius > 0.0):
        return False
    se = sagitta_m * float(radius_stderr) / radius
    if not math.isfinite(se):
        return False
    return sagitta_m - floor > z * se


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


def _replacement_fits(
    cand: SurfaceFit,
    x: NDArray[np.float64],
    td: float,
    floor: float,
    sagitta_m: float,
    radius: float,
    radius_stderr: float,
    z: float,
) -> bool:
    """Whether a simpler kind's refit is consistent with the floor it claims.

    The curved fit was rejected because its departure from the simpler kind
    (``sagitta_m``) is within ``floor`` plus ``z`` standard errors. Its
    inliers lie within ``td`` of it, so a simpler surface that truly stands
    in for it has its inliers' distances within a band of about
    ``2 (td + floor + z stderr)`` (``stderr`` taken as 0 when not finite: an
    undetermined radius is no licence to flatten a sphere). A refit whose
    peak-to-valley exceeds :data:`FAR_BEYOND` times that band has not
    absorbed a systematic bow: it has cut a curved surface (e.g. half a
    noise-free cylinder as a "plane" 1 m from peak to valley against a 20 mm
    floor) and is refused.
    """
    inl = np.asarray(cand.inliers, bool)
    if not np.any(inl):
        return False
    d, _ = residuals(cand.model, x[inl], None)
    ptv = float(np.max(d) - np.min(d))
    se = sagitta_m * float(radius_stderr) / radius if radius > 0.0 else math.inf
    if not math.isfinite(se):
        se = 0.0
    return ptv <= FAR_BEYOND * 2.0 * (td + floor + z * se)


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
    bics = {f.kind: _robust_bic(f.model, x, n, w, sd, sn, td, ta) for f in fits}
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
            cand = _refit_as(best, cyl.model, x, n, w, td, ta, s_ax, half)
            if cand is not None and _replacement_fits(
                cand, x, td, floor(length), s_ax, radius,
                float(best.stderr.get("radius", math.inf)), SAGITTA_SIGMA
            ):
                best = cand
                bics["cylinder"] = _robust_bic(cand.model, x, n, w, sd, sn, td, ta)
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
            cand = _refit_as(best, start, x, n, w, td, ta, s_c, half)
            if cand is not None and _replacement_fits(
                cand, x, td, floor(chord), s_c, radius,
                float(best.stderr.get("radius", math.inf)), SAGITTA_SIGMA
            ):
                rejected = {"rejected_kind": best.kind, "rejected_radius": radius,
                            "rejected_sagitta": s_c, "floor": floor(chord)}
                best = cand
                bics["plane"] = _robust_bic(cand.model, x, n, w, sd, sn, td, ta)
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


def _largest_component(
    points: NDArray[np.float64], radius: float, min_size: int | None = None
) -> NDArray[np.intp]:
    """Indices of the largest connected component of the radius graph.

    With ``min_size``: of every component with at least that many points (the
    largest always). Probing paths are lines: the default radius (from the
    point spacing along the path) cuts a raster into its lines, each of which
    is a patch of the same surface worth keeping, while stray clusters of a
    few points that happen to lie on the model stay out.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    tree = cKDTree(points)
    pairs = tree.query_pairs(radius, output_type="ndarray")
    m = points.shape[0]
    graph = coo_matrix(
        (np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(m, m)
    )
    _, labels = connected_components(graph, directed=False)
    counts = np.bincount(labels)
    if min_size is None:
        return np.flatnonzero(labels == int(np.argmax(counts)))
    big = counts >= max(int(min_size), 1)
    big[int(np.argmax(counts))] = True
    return np.flatnonzero(big[labels])


def _auto_radius(points: NDArray[np.float64]) -> float:
    from scipy.spatial import cKDTree

    k = min(7, points.shape[0])
    dist, _ = cKDTree(points).query(points, k=k)
    return 5.0 * float(np.median(dist[:, -1]))


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class ExtractionNote:
    """Why :func:`extract_surfaces` stopped with points left unassigned.

    Attributes
    ----------
    reason : str
        ``"nothing_fitted"`` (no kind could be fitted to the remaining
        points; ``message`` gives each kind's failure), ``"part_too_small"``
        (the winner's connected parts were all smaller than ``min_inliers``),
        ``"refine_failed"``, ``"max_surfaces"`` or ``"too_few_left"``
        (fewer than ``min_inliers`` points remain).
    n_unassigned : int
        Points (of positive weight) that belong to no extracted surface.
    n_surfaces : int
        Surfaces extracted before the stop.
    message : str
        One sentence for a report.
    """

    reason: str
    n_unassigned: int
    n_surfaces: int
    message: str


def extract_surfaces(
    points: ArrayLike,
    normals: ArrayLike,
    *,
    distance_threshold: float,
    angle_threshold: float,
    kinds: Sequence[str] = KINDS,
    min_inliers: int = 50,
    max_surfaces: int = 10,
    connectivity_radius: float | None = None,
    rng: np.random.Generator | int | None = None,
    weights: ArrayLike | None = None,
    max_trials: int = 2000,
    flatness_tolerance: float | None = None,
    flatness_relative: float | None = None,
    max_radius: float | None = None,
    notes: list[ExtractionNote] | None = None,
) -> list[SurfaceFit]:
    """Extract several surfaces one after the other.

    Each round fits every kind to the remaining points (:func:`fit_surface`,
    with the systematic floor), keeps the largest spatially connected part of
    the winner's inliers, refits on it, and removes those points. It stops
    when fewer than ``min_inliers`` points remain, nothing can be fitted, the
    connected part is too small, a refit fails, or ``max_surfaces`` are
    found; when that leaves points unassigned, an :class:`ExtractionNote`
    saying what was left and why is appended to ``notes`` (if given).

    Parameters
    ----------
    points : array-like, shape (n, 3)
        Positions [m].
    normals : array-like, shape (n, 3)
        Outward normals.
    distance_threshold, angle_threshold : float
        Inlier thresholds [m], [rad].
    kinds : sequence of str, optional
        Candidate kinds.
    min_inliers : int, optional
        Smallest surface accepted (points).
    max_surfaces : int, optional
    connectivity_radius : float, optional
        Points closer than this [m] are neighbours. Default: 5 times the
        median distance of inliers to their 6th nearest inlier (adapted to
        the sampling density of each surface).
    rng : numpy.random.Generator, int or None, optional
    weights : array-like, shape (n,), optional
    max_trials : int, optional
    flatness_tolerance, flatness_relative, max_radius : optional
        The systematic floor of the model selection (:func:`fit_surface`).
    notes : list, optional
        Receives an :class:`ExtractionNote` when the extraction stops with
        points left.

    Returns
    -------
    fits : list of SurfaceFit
        In extraction order; ``inliers`` masks index the input ``points``
        and are disjoint.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> a = np.column_stack([rng.uniform(0, 0.1, (300, 2)), np.zeros(300)])
    >>> b = np.column_stack([np.full(300, 0.1), rng.uniform(0, 0.1, 300),
    ...                      -rng.uniform(0, 0.1, 300)])
    >>> pts = np.vstack([a, b])
    >>> nrm = np.vstack([np.tile([0, 0, 1.0], (300, 1)),
    ...                  np.tile([1.0, 0, 0], (300, 1))])
    >>> fits = extract_surfaces(pts, nrm, distance_threshold=1e-3,
    ...                         angle_threshold=0.2, kinds=["plane"], rng=0)
    >>> [(f.kind, f.n_inliers) for f in fits]
    [('plane', 300), ('plane', 300)]
    """
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    _check_floor_args(flatness_tolerance, flatness_relative, max_radius)
    gen = np.random.default_rng(rng)
    remaining = np.flatnonzero(w > 0.0)
    fits: list[SurfaceFit] = []
    need = max(int(min_inliers), 1)

    n_positive = int(remaining.size)

    def stop(reason: str, message: str) -> None:
        if notes is not None and remaining.size:
            # the points left, and those a refit dropped from an extracted part
            left = n_positive - sum(f.n_inliers for f in fits)
            notes.append(ExtractionNote(
                reason=reason, n_unassigned=int(left), n_surfaces=len(fits),
                message=f"surface extraction stopped after {len(fits)} "
                        f"surface{'s' if len(fits) != 1 else ''} with {left} "
                        f"points unassigned: {message}"))

    while True:
        if remaining.size < need:
            stop("too_few_left", f"fewer than min_inliers = {need} points are left")
            break
        if len(fits) >= max_surfaces:
            stop("max_surfaces", f"max_surfaces = {max_surfaces} surfaces were found")
            break
        xr, nr, wr = x[remaining], n[remaining], w[remaining]
        child = gen.spawn(1)[0]
        try:
            fit = fit_surface(
                xr,
                nr,
                kinds,
                distance_threshold=td,
                angle_threshold=ta,
                rng=child,
                weights=wr,
                max_trials=max_trials,
                min_inliers=min_inliers,
                flatness_tolerance=flatness_tolerance,
                flatness_relative=flatness_relative,
                max_radius=max_radius,
            )
        except FitError as err:
            stop("nothing_fitted", f"no surface of at least {need} inliers could be "
                 f"fitted to them ({err})")
            break
        inl = np.flatnonzero(fit.inliers)
        radius = (
            _auto_radius(xr[inl])
            if connectivity_radius is None
            else float(connectivity_radius)
        )
        if not math.isfinite(radius) or radius <= 0.0:
            raise ValueError(
                f"connectivity_radius: expected a value > 0 [m], got {radius!r}"
            )
        # with the automatic radius (from the spacing along the path) keep every
        # component of at least min_inliers: a raster's lines are patches of
        # one surface; an explicit radius keeps the largest component only
        part = inl[_largest_component(
            xr[inl], radius, min_inliers if connectivity_radius is None else None)]
        if part.size < min_inliers:
            sizes = _component_sizes(xr[inl], radius)
            shown = ", ".join(str(v) for v in sizes[:5])
            shown += ", ..." if sizes.size > 5 else ""
            stop(
                "part_too_small",
                f"the best {fit.kind} has {inl.size} inliers, but its largest "
                f"spatially connected part has only {part.size} (< min_inliers = "
                f"{need}; parts within {radius * 1e3:.3g} mm: {shown} points)",
            )
            break
        wd, wa = _widening(fit)
        try:
            refit = refine_arrays(xr[part], nr[part], wr[part], fit.model, td + wd,
                                  min(ta + wa, 0.5 * math.pi))
        except FitError as err:
            stop(
                "refine_failed",
                f"refitting the {fit.kind} on its {part.size} connected points "
                f"failed ({err})",
            )
            break
        chosen = part[refit.inliers]
        full = np.zeros(x.shape[0], dtype=bool)
        full[remaining[chosen]] = True
        refit = dataclasses.replace(refit, inliers=full, n_inliers=int(full.sum()))
        if fit.flatness is not None:
            refit = dataclasses.replace(refit, flatness=fit.flatness)
        fits.append(with_flatness(refit, x))
        keep = np.ones(remaining.size, dtype=bool)
        keep[part] = False
        remaining = remaining[keep]
    return fits


def _widening(fit: SurfaceFit) -> tuple[float, float]:
    """Threshold widening [m], [rad] for a plane that rejected a curvature: its
    sagitta, at most the floor (a bow the system may put on a flat surface), and
    the turn of its normals across the chord, as :func:`select_model` widened
    them when it replaced a curved winner."""
    flat = fit.flatness
    if flat is None or flat.rejected_kind is None:
        return 0.0, 0.0
    s, r, floor = flat.rejected_sagitta, flat.rejected_radius, flat.floor
    if not (math.isfinite(s) and math.isfinite(r) and r > 0.0 and math.isfinite(floor)):
        return 0.0, 0.0
    s = min(s, floor)
    half_chord = math.sqrt(max(s * (2.0 * r - s), 0.0))
    return s, math.asin(min(half_chord / r, 1.0))


def _component_sizes(points: NDArray[np.float64], radius: float) -> NDArray[np.intp]:
    """Sizes of the connected components of the radius graph, largest first."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    m = points.shape[0]
    graph = coo_matrix(
        (np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(m, m)
    )
    _, labels = connected_components(graph, directed=False)
    return np.sort(np.bincount(labels))[::-1]
