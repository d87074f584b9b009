"""Fit, choose between kinds, and extract several surfaces from one point set.

- :func:`fit_plane`, :func:`fit_cylinder`, :func:`fit_sphere`: RANSAC with
  normals followed by :func:`~surfid.fit.refine.refine`.
- :func:`fit_surface`: fits each requested kind and keeps the one with the
  lowest robust BIC computed with common noise levels (so a flat board is a
  plane, not a cylinder of huge radius).
- :func:`extract_surfaces`: sequential extraction; each accepted surface is
  the largest spatially connected part of the winner's inliers (connected
  components of a :class:`scipy.spatial.cKDTree` radius graph), refitted, then
  removed.

Random streams: an int or Generator ``rng`` is split with
``Generator.spawn`` into one child per kind in :data:`surfid.geometry.KINDS`,
so a kind's result does not depend on which other kinds are requested.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FitError
from ..geometry import KINDS
from .ransac import ransac_arrays
from .refine import refine_arrays
from .result import SurfaceFit, _robust_bic, check_inputs, check_thresholds

__all__ = [
    "extract_surfaces",
    "fit_cylinder",
    "fit_plane",
    "fit_sphere",
    "fit_surface",
    "select_model",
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
    return refine_arrays(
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


def select_model(
    fits: Sequence[SurfaceFit],
    points: ArrayLike,
    normals: ArrayLike,
    *,
    distance_threshold: float,
    angle_threshold: float,
    weights: ArrayLike | None = None,
) -> tuple[SurfaceFit, dict[str, float]]:
    """Choose among candidate fits of the same points by robust BIC.

    All candidates are scored by :func:`~surfid.fit.refine.robust_bic` with
    the same noise levels, the smallest ``sigma_d`` and ``sigma_n`` among them
    (the best-fitting model's), so that extra parameters must buy a real drop
    in the residuals (at least ``ln n`` per parameter).

    Parameters
    ----------
    fits : sequence of SurfaceFit
        Candidates (at most one per kind), fitted to ``points``.
    points, normals : array-like, shape (n, 3)
    distance_threshold, angle_threshold : float
        Inlier thresholds [m], [rad].
    weights : array-like, shape (n,), optional

    Returns
    -------
    best : SurfaceFit
        The winner, with ``bic`` replaced by the common-noise value.
    bics : dict of str to float
        Common-noise BIC of each candidate kind.
    """
    if not fits:
        raise FitError("model selection: no candidate fits")
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    sd = min(f.sigma_d for f in fits)
    sn = min(f.sigma_n for f in fits)
    bics = {f.kind: _robust_bic(f.model, x, n, w, sd, sn, td, ta) for f in fits}
    best = min(fits, key=lambda f: bics[f.kind])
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
) -> SurfaceFit:
    """Fit each kind in ``kinds`` and return the one chosen by robust BIC.

    Kinds that cannot be fitted (``FitError``: e.g. a cylinder on flat data,
    whose samples are all degenerate or whose radius diverges) are skipped.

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
        fits, x, n, distance_threshold=td, angle_threshold=ta, weights=w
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
) -> list[SurfaceFit]:
    """Extract several surfaces one after the other.

    Each round fits every kind to the remaining points (:func:`fit_surface`),
    keeps the largest spatially connected part of the winner's inliers,
    refits on it, and removes those points. It stops when fewer than
    ``min_inliers`` points remain, nothing can be fitted, the connected part
    is too small, or ``max_surfaces`` are found.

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
    >>> nrm = np.vstack([np.tile([0, 0, 1.0], (300, 1)), np.tile([1.0, 0, 0], (300, 1))])
    >>> fits = extract_surfaces(pts, nrm, distance_threshold=1e-3,
    ...                         angle_threshold=0.2, kinds=["plane"], rng=0)
    >>> [(f.kind, f.n_inliers) for f in fits]
    [('plane', 300), ('plane', 300)]
    """
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    gen = np.random.default_rng(rng)
    remaining = np.flatnonzero(w > 0.0)
    fits: list[SurfaceFit] = []
    while len(fits) < max_surfaces and remaining.size >= max(min_inliers, 1):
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
            )
        except FitError:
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
            break
        mask = np.zeros(remaining.size, dtype=bool)
        mask[part] = True
        try:
            fit = refine_arrays(xr[part], nr[part], wr[part], fit.model, td, ta)
        except FitError:
            break
        chosen = part[fit.inliers]
        full = np.zeros(x.shape[0], dtype=bool)
        full[remaining[chosen]] = True
        fits.append(dataclasses.replace(fit, inliers=full, n_inliers=int(full.sum())))
        keep = np.ones(remaining.size, dtype=bool)
        keep[part] = False
        remaining = remaining[keep]
    return fits
