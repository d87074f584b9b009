"""Sequential extraction of several surfaces from one point set.

:func:`extract_surfaces`: each round fits every kind to the remaining points
(:func:`surfid.fit.fit_surface`); the accepted surface is the largest
spatially connected part of the winner's inliers (connected components of a
:class:`scipy.spatial.cKDTree` radius graph), refitted, then removed. Every
early stop is described by an :class:`ExtractionNote`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FitError
from .checks import check_inputs, check_thresholds
from .floor import _check_floor_args
from .primitives import KINDS
from .refine import refine_arrays
from .result import SurfaceFit
from .surface import fit_surface, with_flatness

__all__ = ["ExtractionNote", "extract_surfaces"]


def _component_labels(tree, radius: float) -> NDArray[np.intp]:
    """Connected-component label of each point of ``tree`` (a
    :class:`scipy.spatial.cKDTree`) in its radius graph."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pairs = tree.query_pairs(radius, output_type="ndarray")
    m = tree.n
    graph = coo_matrix(
        (np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(m, m)
    )
    _, labels = connected_components(graph, directed=False)
    return labels


def _largest_component(
    labels: NDArray[np.intp], min_size: int | None = None
) -> NDArray[np.intp]:
    """Indices of the largest connected component (``labels`` from
    :func:`_component_labels`).

    With ``min_size``: of every component with at least that many points (the
    largest always). Probing paths are lines: the default radius (from the
    point spacing along the path) cuts a raster into its lines, each of which
    is a patch of the same surface worth keeping, while stray clusters of a
    few points that happen to lie on the model stay out.
    """
    counts = np.bincount(labels)
    if min_size is None:
        return np.flatnonzero(labels == int(np.argmax(counts)))
    big = counts >= max(int(min_size), 1)
    big[int(np.argmax(counts))] = True
    return np.flatnonzero(big[labels])


def _auto_radius(tree) -> float:
    """5 times the median distance of the points of ``tree`` to their 6th nearest."""
    k = min(7, tree.n)
    dist, _ = tree.query(tree.data, k=k)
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
    from scipy.spatial import cKDTree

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
        tree = cKDTree(xr[inl])  # one tree for the radius and the components
        radius = (
            _auto_radius(tree)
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
        labels = _component_labels(tree, radius)
        part = inl[_largest_component(
            labels, min_inliers if connectivity_radius is None else None)]
        if part.size < min_inliers:
            sizes = np.sort(np.bincount(labels))[::-1]  # largest first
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
