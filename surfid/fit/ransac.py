"""RANSAC with normals for planes, cylinders and spheres.

Minimal samples use the measured normals:

- plane: one point and its normal;
- sphere: two points whose normals differ by at least ``min_normal_angle``;
  the radius solves ``p2 - p1 = r (n2 - n1)`` in least squares;
- cylinder: two points with well-separated normals; the axis is ``n1 x n2``
  and the circle in the plane across the axis is found as for the sphere.

Samples whose normals are too close, or that give a non-positive or too
large radius, are *degenerate* and counted. A point is an inlier when its
orthogonal distance is within ``distance_threshold`` [m] **and** its normal is
within ``angle_threshold`` [rad] of the model normal; hypotheses are scored in
batches (numpy broadcasting over hypotheses x points). The best hypothesis is
polished by local optimisation (LO-RANSAC: refit on its inliers and rescore),
which matters when normals are noisy. Above 4096 points hypotheses are scored
on a random subset; the best one's count is scaled to the whole cloud (with
its sampling standard error) and then confirmed on all points, so a surface
holding a small fraction of a large cloud is accepted on its real size. The
random stream comes only from ``rng``; all reductions avoid BLAS so the same
seed gives the same result whatever the thread count. See
``docs/fitting.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import FitError
from .checks import _classify, check_inputs, check_thresholds
from .local import residuals
from .primitives import KINDS, Cylinder, Plane, Primitive, Sphere
from .refine import _lm

__all__ = ["RansacResult", "ransac", "ransac_arrays"]

_SAMPLE_SIZE = {"plane": 1, "cylinder": 2, "sphere": 2}
_BATCHES = (16, 32, 64)  # hypotheses per batch: first, second, then all later
_MAX_SCORE_POINTS = 4096  # hypotheses are scored on a random subset above this
SAMPLING_Z = 4.0
"""Standard errors of the subset's scaled inlier count by which it may fall short
of ``min_inliers`` and still be confirmed on all points (a surface of exactly
``min_inliers`` points falls further short by chance with probability 3e-5)."""


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RansacResult:
    """Outcome of :func:`ransac`.

    Attributes
    ----------
    model : Plane, Cylinder or Sphere
        Best model, refitted on its consensus set (of the scored subset).
    inliers : ndarray of bool, shape (n,)
        Points within both thresholds of ``model`` (all points, not only the
        scored subset).
    n_trials : int
        Minimal samples drawn.
    n_degenerate : int
        Samples that gave no hypothesis (close normals, bad radius).
    rms : float
        RMS orthogonal distance of the inliers [m].
    confidence : float
        Probability that at least one all-inlier minimal sample of ``model``'s
        consensus set was drawn in ``n_trials`` (judged from its inlier
        ratio); below ``stop_probability`` when ``max_trials`` cut the search
        short.
    """

    model: Primitive
    inliers: NDArray[np.bool_]
    n_trials: int
    n_degenerate: int
    rms: float
    confidence: float = math.nan

    def __post_init__(self) -> None:
        inl = np.array(self.inliers, dtype=bool)
        if inl.ndim != 1:
            raise ValueError(f"inliers: expected shape (n,), got {inl.shape}")
        inl.setflags(write=False)
        object.__setattr__(self, "inliers", inl)

    @property
    def n_inliers(self) -> int:
        """Number of inliers."""
        return int(np.count_nonzero(self.inliers))


# --------------------------------------------------------------------------
# hypotheses from minimal samples, vectorised over the batch


def _bdot(x: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """(s, 3) points · (m, 3) vectors -> (m, s), without BLAS."""
    return (
        v[:, 0, None] * x[None, :, 0]
        + v[:, 1, None] * x[None, :, 1]
        + v[:, 2, None] * x[None, :, 2]
    )


def _rowdot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _two_point_circle(
    p1: NDArray[np.float64],
    n1: NDArray[np.float64],
    p2: NDArray[np.float64],
    n2: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Radius and centre with ``p_i = c + r n_i`` in least squares (batch)."""
    dn = n2 - n1
    r = _rowdot(p2 - p1, dn) / _rowdot(dn, dn)
    c = 0.5 * ((p1 - r[:, None] * n1) + (p2 - r[:, None] * n2))
    return r, c


def _hypotheses(
    kind: str,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    idx: NDArray[np.intp],
    cos_min_sep: float,
    max_radius: float,
) -> tuple[dict[str, NDArray[np.float64]], NDArray[np.bool_]]:
    """Parameters of a batch of hypotheses and the mask of valid ones."""
    if kind == "plane":
        nn = n[idx[:, 0]]
        return {"normal": nn, "offset": _rowdot(nn, x[idx[:, 0]])}, np.ones(
            idx.shape[0], bool
        )
    p1, p2 = x[idx[:, 0]], x[idx[:, 1]]
    n1, n2 = n[idx[:, 0]], n[idx[:, 1]]
    cos12 = _rowdot(n1, n2)
    separated = cos12 <= cos_min_sep
    with np.errstate(invalid="ignore", divide="ignore"):
        if kind == "sphere":
            r, c = _two_point_circle(p1, n1, p2, n2)
            valid = separated & (r > 0.0) & (r <= max_radius)
            return {"center": c, "radius": r}, valid
        a = np.cross(n1, n2)
        a /= np.sqrt(_rowdot(a, a))[:, None]
        # n1, n2 are exactly perpendicular to a; project the points
        q1 = p1 - _rowdot(p1, a)[:, None] * a
        q2 = p2 - _rowdot(p2, a)[:, None] * a
        r, c = _two_point_circle(q1, n1, q2, n2)
    valid = separated & (r > 0.0) & (r <= max_radius)
    return {"axis": a, "point": c, "radius": r}, valid


def _score(
    kind: str,
    hyp: dict[str, NDArray[np.float64]],
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    td: float,
    cos_t: float,
) -> NDArray[np.float64]:
    """Weighted inlier count of each hypothesis (m,) on points (s, 3)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        if kind == "plane":
            nn = hyp["normal"]
            dist = np.abs(_bdot(x, nn) - hyp["offset"][:, None])
            cos = _bdot(n, nn)
        elif kind == "sphere":
            c = hyp["center"]
            xx = _rowdot(x, x)
            g2 = xx[None, :] - 2.0 * _bdot(x, c) + _rowdot(c, c)[:, None]
            g = np.sqrt(np.maximum(g2, 0.0))
            dist = np.abs(g - hyp["radius"][:, None])
            cos = (_rowdot(n, x)[None, :] - _bdot(n, c)) / g
        else:
            a, q = hyp["axis"], hyp["point"]
            xx = _rowdot(x, x)
            wa = _bdot(x, a) - _rowdot(q, a)[:, None]
            w2 = xx[None, :] - 2.0 * _bdot(x, q) + _rowdot(q, q)[:, None]
            h = np.sqrt(np.maximum(w2 - wa * wa, 0.0))
            dist = np.abs(h - hyp["radius"][:, None])
            nw = _rowdot(n, x)[None, :] - _bdot(n, q)
            cos = (nw - wa * _bdot(n, a)) / h
        ok = (dist <= td) & (cos >= cos_t)
    return np.sum(np.where(ok, w[None, :], 0.0), axis=1)


def _model(kind: str, hyp: dict[str, NDArray[np.float64]], j: int) -> Primitive:
    if kind == "plane":
        return Plane(normal=hyp["normal"][j], offset=float(hyp["offset"][j]))
    if kind == "sphere":
        return Sphere(center=hyp["center"][j], radius=float(hyp["radius"][j]))
    return Cylinder(
        axis_point=hyp["point"][j],
        axis_direction=hyp["axis"][j],
        radius=float(hyp["radius"][j]),
    )


def _weighted_count(
    model: Primitive, x, n, w, td, ta
) -> tuple[float, NDArray[np.bool_]]:
    inl = _classify(model, x, n, td, ta)
    return float(np.sum(w[inl])), inl


def _local_optimise(
    model: Primitive,
    score: float,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    td: float,
    ta: float,
    max_radius: float,
) -> tuple[Primitive, float]:
    """Refit on the inliers (first with relaxed thresholds) while the score grows."""
    k = model.n_params
    previous = None
    for loosen in (3.0, 1.5, 1.0):
        _, inl = _weighted_count(model, x, n, w, loosen * td, min(loosen, 1.5) * ta)
        if int(np.count_nonzero(inl)) < 2 * k:
            break
        if previous is not None and np.array_equal(inl, previous):
            break
        previous = inl
        try:
            cand, _ = _lm(
                model, x[inl], n[inl], w[inl], sigma_d=td / 3.0, sigma_n=ta / 3.0,
                max_iterations=4, max_radius=max_radius,
            )
        except FitError:
            break
        cand_score, _ = _weighted_count(cand, x, n, w, td, ta)
        if cand_score < score:
            if loosen > 1.0:
                continue
            break
        model, score = cand, cand_score
    return model, score


def _required_trials(ratio: float, m: int, p: float) -> float:
    """Minimal samples needed to draw an all-inlier one with probability p."""
    if ratio <= 0.0:
        return math.inf
    good = ratio**m
    if good >= 1.0:
        return 1.0
    return math.log(1.0 - p) / math.log1p(-good)


def _sample_probability(ratio: float, m: int, trials: int) -> float:
    """Probability that ``trials`` samples of size m hit an all-inlier one."""
    good = min(max(ratio, 0.0), 1.0) ** m
    if good >= 1.0:
        return 1.0
    return -math.expm1(trials * math.log1p(-good))


def _scaled_count(
    inl: NDArray[np.bool_], ws: NDArray[np.float64], total_w: float
) -> tuple[float, float]:
    """Weighted inlier count of the subset scaled to the cloud, and its std error.

    The subset is a simple random sample (without replacement) of s of the
    cloud's N points; with y = w * inlier, N * mean(y) estimates the cloud's
    count with variance N^2 var(y) / s * (N - s) / (N - 1).
    """
    y = np.where(inl, ws, 0.0)
    s = y.size
    mean_w = float(np.mean(ws)) if s else 0.0
    n_cloud = total_w / mean_w if mean_w > 0.0 else float(s)
    est = n_cloud * float(np.mean(y)) if s else 0.0
    if s < 2 or n_cloud <= s:
        return est, 0.0
    fpc = (n_cloud - s) / max(n_cloud - 1.0, 1.0)
    se = n_cloud * math.sqrt(float(np.var(y, ddof=1)) / s * fpc)
    return est, se


def ransac(
    points: ArrayLike,
    normals: ArrayLike,
    kind: str,
    *,
    distance_threshold: float,
    angle_threshold: float,
    max_trials: int = 2000,
    stop_probability: float = 0.999,
    rng: np.random.Generator | int | None = None,
    weights: ArrayLike | None = None,
    min_inliers: int | None = None,
    min_normal_angle: float = math.radians(10.0),
    max_radius: float | None = None,
) -> RansacResult:
    """Fit one primitive robustly with RANSAC on points and normals.

    Parameters
    ----------
    points : array-like, shape (n, 3)
        Positions [m].
    normals : array-like, shape (n, 3)
        Outward normals (normalised here).
    kind : {"plane", "cylinder", "sphere"}
        Primitive to fit.
    distance_threshold : float
        Inlier limit on the orthogonal distance [m] (e.g. 4 sigma_d).
    angle_threshold : float
        Inlier limit on the normal angle [rad] (e.g. 4 sigma_n).
    max_trials : int, optional
        Upper bound on minimal samples drawn.
    stop_probability : float, optional
        Stop once an all-inlier sample has been drawn with this probability,
        judged from the best inlier ratio so far.
    rng : numpy.random.Generator, int or None, optional
        Random source, passed to :func:`numpy.random.default_rng`.
    weights : array-like, shape (n,), optional
        Non-negative per-point weights for scoring and refitting.
    min_inliers : int, optional
        Fewest inliers accepted (weighted count over all points); default
        ``max(2 k, 10)`` (k parameters). Above 4096 points the subset's count
        is scaled to the cloud and confirmed on all points.
    min_normal_angle : float, optional
        Two-point samples need normals at least this far apart [rad].
    max_radius : float, optional
        Largest radius accepted [m]; default 100 times the bounding-box
        diagonal of the (scored) points.

    Returns
    -------
    result : RansacResult

    Raises
    ------
    FitError
        Too few points, or no hypothesis reached ``min_inliers``; the message
        gives the best count and, when ``max_trials`` was too small to sample
        a surface of ``min_inliers`` points reliably, the trials needed.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> pts = np.column_stack([rng.uniform(-0.1, 0.1, (300, 2)), np.zeros(300)])
    >>> nrm = np.tile([0.0, 0.0, 1.0], (300, 1))
    >>> res = ransac(pts, nrm, "plane", distance_threshold=1e-3,
    ...              angle_threshold=0.1, rng=0)
    >>> res.n_inliers, res.model.normal.round(6).tolist()
    (300, [0.0, 0.0, 1.0])
    """
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {list(KINDS)}, got {kind!r}")
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    if not 0.0 < stop_probability < 1.0:
        raise ValueError(
            f"stop_probability: expected a value in (0, 1), got {stop_probability!r}"
        )
    if int(max_trials) < 1:
        raise ValueError(f"max_trials: expected >= 1, got {max_trials!r}")
    return ransac_arrays(
        x,
        n,
        w,
        kind,
        td,
        ta,
        max_trials=int(max_trials),
        stop_probability=stop_probability,
        rng=rng,
        min_inliers=min_inliers,
        min_normal_angle=min_normal_angle,
        max_radius=max_radius,
    )


def ransac_arrays(
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    kind: str,
    td: float,
    ta: float,
    *,
    max_trials: int = 2000,
    stop_probability: float = 0.999,
    rng: np.random.Generator | int | None = None,
    min_inliers: int | None = None,
    min_normal_angle: float = math.radians(10.0),
    max_radius: float | None = None,
) -> RansacResult:
    """:func:`ransac` on validated arrays (unit normals, weights (n,))."""
    gen = np.random.default_rng(rng)
    m = _SAMPLE_SIZE[kind]
    k = {"plane": 3, "cylinder": 5, "sphere": 4}[kind]
    need = max(2 * k, 10) if min_inliers is None else int(min_inliers)
    total = x.shape[0]
    if total < max(need, m):
        raise FitError(f"{kind} RANSAC: {total} points, need at least {max(need, m)}")
    if total > _MAX_SCORE_POINTS:
        sub = np.sort(gen.choice(total, _MAX_SCORE_POINTS, replace=False))
        xs, ns, ws = x[sub], n[sub], w[sub]
    else:
        xs, ns, ws = x, n, w
    if max_radius is None:
        span = xs.max(axis=0) - xs.min(axis=0)
        max_radius = 100.0 * max(float(np.linalg.norm(span)), td)
    s = xs.shape[0]
    cos_t = math.cos(ta)
    cos_sep = math.cos(min_normal_angle)
    total_w = float(np.sum(ws))
    best: Primitive | None = None
    best_score = -1.0
    n_trials = n_degenerate = n_batches = 0
    required = math.inf
    while n_trials < max_trials and n_trials < required:
        b = min(_BATCHES[min(n_batches, len(_BATCHES) - 1)], int(max_trials) - n_trials)
        n_batches += 1
        first = gen.integers(0, s, size=b)
        if m == 1:
            idx = first[:, None]
        else:
            second = (first + 1 + gen.integers(0, s - 1, size=b)) % s
            idx = np.stack([first, second], axis=1)
        n_trials += b
        hyp, valid = _hypotheses(kind, xs, ns, idx, cos_sep, max_radius)
        n_degenerate += int(np.count_nonzero(~valid))
        if not np.any(valid):
            continue
        hyp = {key: val[valid] for key, val in hyp.items()}
        scores = _score(kind, hyp, xs, ns, ws, td, cos_t)
        j = int(np.argmax(scores))
        if scores[j] <= best_score:
            continue
        try:
            cand = _model(kind, hyp, j)
        except ValueError:
            continue
        cand, cand_score = _local_optimise(
            cand, float(scores[j]), xs, ns, ws, td, ta, max_radius
        )
        if cand_score > best_score:
            best, best_score = cand, cand_score
            required = _required_trials(best_score / total_w, m, stop_probability)
    if best is None:
        # every sample degenerate: more trials would not help
        raise FitError(
            f"{kind} RANSAC: best model has 0 inliers of {s} scored points, need at "
            f"least {need} ({n_trials} trials, {n_degenerate} degenerate)"
            + ("" if n_degenerate == n_trials else
               _search_note(need, total, m, n_trials, max_trials, stop_probability))
        )
    scored_inl = _classify(best, xs, ns, td, ta)
    if s < total:
        est, se = _scaled_count(scored_inl, ws, float(np.sum(w)))
        if est + SAMPLING_Z * se < need:
            raise FitError(
                f"{kind} RANSAC: best model has about {est:.0f} ± {se:.0f} inliers "
                f"({int(np.count_nonzero(scored_inl))} of {s} scored points, scaled to "
                f"all {total}), need at least {need} ({n_trials} trials, "
                f"{n_degenerate} degenerate)"
                + _search_note(need, total, m, n_trials, max_trials, stop_probability)
            )
    d, cos = residuals(best, x, n)
    inl = (np.abs(d) <= td) & (cos >= cos_t)
    found = float(np.sum(w[inl]))
    if found < need:
        n_scored = int(np.count_nonzero(scored_inl))
        where = (
            f"of {total} points"
            if s == total
            else f"of all {total} points ({n_scored} of {s} scored)"
        )
        raise FitError(
            f"{kind} RANSAC: best model has {found:.0f} inliers {where}, need at least "
            f"{need} ({n_trials} trials, {n_degenerate} degenerate)"
            + _search_note(need, total, m, n_trials, max_trials, stop_probability)
        )
    d_in = d[inl]
    rms = float(np.sqrt(np.mean(d_in * d_in))) if d_in.size else math.nan
    ratio = found / max(float(np.sum(w)), 1e-300)
    return RansacResult(
        model=best, inliers=inl, n_trials=n_trials, n_degenerate=n_degenerate, rms=rms,
        confidence=_sample_probability(ratio, m, n_trials),
    )


def _search_note(
    need: int, total: int, m: int, n_trials: int, max_trials: int, p: float
) -> str:
    """Say whether the search was long enough to find a surface of ``need`` points."""
    ratio = need / max(total, 1)
    prob = _sample_probability(ratio, m, n_trials)
    if prob >= p or n_trials < max_trials:
        return ""
    req = _required_trials(ratio, m, p)
    return (
        f"; a surface of {need} of {total} points would have been sampled with "
        f"probability {prob:.2f} only: max_trials {max_trials} is below the "
        f"{req:.0f} trials needed for {p:g}"
    )
