"""Result of a surface fit, its uncertainty and the model-selection criterion.

:class:`SurfaceFit` (frozen) with, for planes, its :class:`Flatness`; the
covariance and coverage diagnostics of the local parameters
(:func:`uncertainty`), the robust BIC
(:func:`robust_bic`, :func:`parameter_penalty`) and the input checks shared by
the fitters. Conventions are in ``docs/fitting.md``.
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
from ..units import DEG, MM
from .local import (
    PARAM_NAMES,
    NormalEquations,
    frame_columns,
    grouped_stderr,
    residuals,
)
from .primitives import Cylinder, Plane, Primitive

__all__ = [
    "ENTANGLEMENT_LIMIT",
    "NORMALS_ONLY_LIMIT",
    "Flatness",
    "SurfaceFit",
    "check_inputs",
    "check_thresholds",
    "classify",
    "flatness_of",
    "parameter_penalty",
    "robust_bic",
    "uncertainty",
]

#: marginal / conditional standard-error ratio above which a parameter is
#: flagged (it is strongly entangled with others by the probed region)
ENTANGLEMENT_LIMIT = 10.0
#: a parameter is flagged when quartering the normals' information (doubling
#: sigma_n) would grow its standard error by more than this factor: the
#: normals then carry at least 2/3 of its information (a parameter known only
#: through the normals gives 2)
NORMALS_ONLY_LIMIT = math.sqrt(2.0)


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
        raise ValueError(
            f"normals: expected non-zero vectors, {int(np.sum(norm < 1e-12))} are zero"
        )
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


def check_thresholds(
    distance_threshold: float, angle_threshold: float
) -> tuple[float, float]:
    """Validate the inlier thresholds [m] and [rad]."""
    td, ta = float(distance_threshold), float(angle_threshold)
    if not (math.isfinite(td) and td > 0.0):
        raise ValueError(
            f"distance_threshold: expected a value > 0 [m], got {distance_threshold!r}"
        )
    if not (math.isfinite(ta) and 0.0 < ta < math.pi):
        raise ValueError(
            f"angle_threshold: expected a value in (0, pi) [rad], got {angle_threshold!r}"
        )
    return td, ta


def classify(
    model: Primitive,
    points: ArrayLike,
    normals: ArrayLike,
    distance_threshold: float,
    angle_threshold: float,
) -> NDArray[np.bool_]:
    """Inliers: ``|d| <= distance_threshold`` and angle ``<= angle_threshold``.

    Both tests must pass; they are separate, not one mixed score.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
    points : array-like, shape (n, 3)
        Positions [m].
    normals : array-like, shape (n, 3)
        Measured normals (normalised here).
    distance_threshold : float
        Orthogonal distance limit [m].
    angle_threshold : float
        Limit of the angle between measured and model normal [rad].

    Returns
    -------
    inliers : ndarray of bool, shape (n,)

    Examples
    --------
    >>> from surfid.fit.primitives import Plane
    >>> classify(Plane(normal=[0, 0, 1], offset=0.0),
    ...          [[0, 0, 1e-4], [0, 0, 5e-3], [0, 0, 0]],
    ...          [[0, 0, 2.0], [0, 0, 1], [1, 0, 0]], 1e-3, 0.2).tolist()
    [True, False, False]
    """
    x, n, _ = check_inputs(points, normals, None)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    return _classify(model, x, n, td, ta)


def _classify(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    td: float,
    ta: float,
) -> NDArray[np.bool_]:
    """:func:`classify` on validated arrays (unit normals)."""
    d, cos = residuals(model, x, n)
    return (np.abs(d) <= td) & (cos >= math.cos(ta))


# --------------------------------------------------------------------------
# result


@dataclass(frozen=True, slots=True, kw_only=True)
class Flatness:
    """How flat a fitted plane's points are, and the curvature that was rejected.

    Attributes
    ----------
    peak_to_valley : float
        Largest minus smallest orthogonal residual of the inliers from the
        fitted plane [m] (noise included).
    rms : float
        RMS of those residuals [m].
    rejected_kind : {"cylinder", "sphere"} or None
        The best curved alternative fitted to the same points (None if no
        curved kind was fitted).
    rejected_radius : float
        Its radius [m] (nan if none).
    rejected_sagitta : float
        Its sagitta over the probed extent [m] (nan if none): how far the
        curved surface departs from flat across the points
        (``docs/fitting.md``, "Systematic floor").
    floor : float
        The systematic floor the sagitta was weighed against [m] (nan if none).
    """

    peak_to_valley: float
    rms: float
    rejected_kind: str | None = None
    rejected_radius: float = math.nan
    rejected_sagitta: float = math.nan
    floor: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (SI; nan as None)."""

        def num(v: float) -> float | None:
            return float(v) if math.isfinite(v) else None

        return {
            "peak_to_valley_m": num(self.peak_to_valley),
            "rms_m": num(self.rms),
            "rejected_kind": self.rejected_kind,
            "rejected_radius_m": num(self.rejected_radius),
            "rejected_sagitta_m": num(self.rejected_sagitta),
            "floor_m": num(self.floor),
        }


def flatness_of(
    model: Plane,
    points: ArrayLike,
    *,
    rejected_kind: str | None = None,
    rejected_radius: float = math.nan,
    rejected_sagitta: float = math.nan,
    floor: float = math.nan,
) -> Flatness:
    """Peak-to-valley and RMS of the orthogonal residuals of points from a plane.

    Parameters
    ----------
    model : Plane
    points : array-like, shape (n, 3)
        The plane's inliers [m].
    rejected_kind, rejected_radius, rejected_sagitta, floor : optional
        The curved alternative that was rejected (see :class:`Flatness`).

    Returns
    -------
    Flatness

    Examples
    --------
    >>> f = flatness_of(Plane(normal=[0, 0, 1], offset=0.0),
    ...                 [[0, 0, -1e-3], [1, 0, 2e-3], [0, 1, 0.0]])
    >>> round(f.peak_to_valley * 1e3, 6), round(f.rms * 1e3, 4)
    (3.0, 1.291)
    """
    x = as_points(points, "points").reshape(-1, 3)
    if x.shape[0] == 0:
        return Flatness(peak_to_valley=math.nan, rms=math.nan)
    d = x @ model.normal - model.offset
    return Flatness(
        peak_to_valley=float(np.max(d) - np.min(d)),
        rms=float(np.sqrt(np.mean(d * d))),
        rejected_kind=rejected_kind,
        rejected_radius=float(rejected_radius),
        rejected_sagitta=float(rejected_sagitta),
        floor=float(floor),
    )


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
        mainly through the normals (doubling sigma_n would grow its standard
        error by more than ``NORMALS_ONLY_LIMIT``).
    extent : mapping of str to float
        Probed extent: plane ``size_x``, ``size_y`` [m]; cylinder ``angle``
        [rad], ``length`` [m]; sphere ``half_angle`` [rad] about the cap axis.
    bic : float
        Robust Bayesian information criterion (:func:`robust_bic`) over the
        points given to the fit; lower is better.
    n_iterations : int
        Levenberg-Marquardt iterations done.
    flatness : Flatness or None
        Planes chosen by :func:`surfid.fit.fit_surface` (and
        :func:`surfid.fit.fit_plane`): peak-to-valley and RMS of the inliers'
        residuals and the curvature rejected; None for other kinds or fits
        made by :func:`surfid.fit.refine` alone.
    normals_check : NormalsCheck or None
        The consistency test of the normals against the points
        (:mod:`surfid.fit.consistency`); when ``normals_check.flagged`` the
        normals were down-weighted in the directions both fix (by
        ``normals_check.sigma_n_factor``; ``sigma_n`` stays the estimated
        noise) and the covariance widened.
        None if not tested.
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
    flatness: Flatness | None = None
    normals_check: Any = None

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
# uncertainty and model selection


def _extent(
    model: Primitive,
    x: NDArray[np.float64],
    inl: NDArray[np.bool_],
    frame: NDArray[np.float64],
) -> dict[str, float]:
    u, v, z = (c[inl] for c in frame_columns(x, frame))
    if isinstance(model, Plane):
        return {"size_x": float(np.ptp(u)), "size_y": float(np.ptp(v))}
    if isinstance(model, Cylinder):
        # largest empty gap of the azimuths, on a 0.1° histogram (O(n))
        bins = 3600
        ang = np.arctan2(v, u)
        idx = np.minimum(
            ((ang + np.pi) * (bins / (2.0 * np.pi))).astype(np.intp), bins - 1
        )
        occupied = np.bincount(idx, minlength=bins) > 0
        longest = _longest_circular_run(~occupied)
        if 0 < longest < bins:
            # exact: the azimuths' range, measured from the middle of the gap
            start = _longest_circular_run_start(~occupied)
            mid = -np.pi + (start + 0.5 * longest) * (2.0 * np.pi / bins)
            rel = np.mod(ang - mid, 2.0 * np.pi)
            return {"angle": float(np.ptp(rel)), "length": float(np.ptp(z))}
        gap = min(longest, bins) * (2.0 * np.pi / bins)
        return {"angle": float(2.0 * np.pi - gap), "length": float(np.ptp(z))}
    cz = z / np.sqrt(u * u + v * v + z * z)
    return {"half_angle": float(np.arccos(np.clip(cz.min(), -1.0, 1.0)))}


def _longest_circular_run_start(flags: NDArray[np.bool_]) -> int:
    """Index where the longest circular run of True starts (flags neither all
    True nor all False)."""
    start = int(np.argmin(flags))  # rotate so that the array starts with False
    f = np.concatenate([np.roll(flags, -start), [False]]).astype(np.int8)
    edges = np.diff(np.concatenate([[0], f]))
    ups, downs = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    j = int(np.argmax(downs - ups))
    return (int(ups[j]) + start) % flags.size


def _longest_circular_run(flags: NDArray[np.bool_]) -> int:
    """Length of the longest run of True in a circular boolean array."""
    if flags.all():
        return int(flags.size)
    if not flags.any():
        return 0
    start = int(np.argmin(flags))  # rotate so that the array starts with False
    f = np.concatenate([np.roll(flags, -start), [False]]).astype(np.int8)
    edges = np.diff(np.concatenate([[0], f]))
    return int(np.max(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)))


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
    kind: str,
    eq: NormalEquations,
    sum_w: float,
    sigma_d: float,
    sigma_n: float,
) -> tuple[NDArray[np.float64], tuple[str, ...]]:
    """Covariance (k, k) of the local parameters and the poorly determined names.

    ``eq`` holds the normal equations at the optimum over the inliers, whose
    weights sum to ``sum_w``. The covariance is the sandwich
    ``H⁻¹ M H⁻¹`` with ``H`` the weighted Gauss-Newton matrix and ``M`` the
    same sums weighted by the observed residual variances of distances and
    normals; when ``sigma_d``, ``sigma_n`` are the estimated noise levels (the
    default) it reduces to ``s² H⁻¹``, the inverse matrix scaled by the
    residual variance.
    """
    names = PARAM_NAMES[kind]
    k = len(names)
    sd2, sn2 = sigma_d**2, sigma_n**2
    dof = 3.0 * sum_w - k
    if dof <= 0:
        return np.full((k, k), np.inf), names
    # residual variances of each kind of residual (dof-corrected)
    corr = 3.0 * sum_w / dof
    vd = eq.s_d / sum_w * corr
    vn = eq.s_n / (2.0 * sum_w) * corr
    h = eq.h_d / sd2 + eq.h_n / sn2
    meat = eq.h_d * (vd / sd2**2) + eq.h_n * (vn / sn2**2)
    hi = _inverse(h)
    cov = np.full((k, k), np.inf)
    ok = np.isfinite(np.diag(hi))
    if np.any(ok):
        sub = hi[np.ix_(ok, ok)]
        cov[np.ix_(ok, ok)] = sub @ meat[np.ix_(ok, ok)] @ sub
    # a negative variance is round-off of a (nearly) singular H: not determined
    neg = np.flatnonzero(~(np.diag(cov) >= 0.0))
    cov[neg, :] = np.inf
    cov[:, neg] = np.inf
    # coverage diagnostics on the effective information (noise as estimated)
    info = eq.h_d / max(vd, 1e-300) + eq.h_n / max(vn, 1e-300)
    var = np.diag(_inverse(info))
    with np.errstate(divide="ignore", invalid="ignore"):
        entangled = np.sqrt(var * np.diag(info))
        var_weak = np.diag(
            _inverse(eq.h_d / max(vd, 1e-300) + eq.h_n / (4.0 * max(vn, 1e-300)))
        )
        normals_only = np.sqrt(var_weak / var)
    poor = tuple(
        name
        for j, name in enumerate(names)
        if not np.isfinite(cov[j, j])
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
    """Bayesian information criterion with a robust (inlier + uniform) likelihood.

    Each point costs ``-2 ln(exp(-χ²/2) + exp(-τ²/2))`` with
    ``χ² = d²/σ_d² + |n - n̂|²/σ_n²`` and ``τ²`` the χ² of a point at both
    thresholds: about χ² for points on the model, about τ² for points off it
    (outliers, other surfaces), smooth in between so that no single
    borderline point flips a comparison. The total plus ``k`` times
    :func:`parameter_penalty` (k = parameter count; ``max(ln Σw,
    2 ln(L / σ_d))``, L the bounding-box diagonal of the points) is returned.
    Models compared must use the same ``sigma_d`` and ``sigma_n``.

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
    >>> from surfid.fit.primitives import Plane
    >>> pts = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    >>> nrm = np.tile([0.0, 0.0, 1.0], (3, 1))
    >>> b = robust_bic(Plane(normal=[0, 0, 1], offset=0.0), pts, nrm, sigma_d=1e-3,
    ...                sigma_n=0.05, distance_threshold=4e-3, angle_threshold=0.2)
    >>> bool(np.isclose(b, 3 * 2 * np.log(np.sqrt(2) / 1e-3), atol=1e-6))
    True
    """
    x, n, w = check_inputs(points, normals, weights)
    td, ta = check_thresholds(distance_threshold, angle_threshold)
    return _robust_bic(model, x, n, w, float(sigma_d), float(sigma_n), td, ta)


def _robust_bic(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    sigma_d: float,
    sigma_n: float,
    td: float,
    ta: float,
) -> float:
    d, cos = residuals(model, x, n)
    return _bic_from_residuals(
        model.n_params, d, cos, w, sigma_d, sigma_n, td, ta, _data_extent(x)
    )


def _bic_from_residuals(
    k: int,
    d: NDArray[np.float64],
    cos: NDArray[np.float64],
    w: NDArray[np.float64],
    sigma_d: float,
    sigma_n: float,
    td: float,
    ta: float,
    extent: float,
) -> float:
    chi2 = d * d / sigma_d**2 + np.maximum(2.0 - 2.0 * cos, 0.0) / sigma_n**2
    tau2 = (td / sigma_d) ** 2 + (2.0 - 2.0 * math.cos(ta)) / sigma_n**2
    cost = float(np.sum(w * (-2.0 * np.logaddexp(-0.5 * chi2, -0.5 * tau2))))
    return cost + k * parameter_penalty(float(np.sum(w)), extent, sigma_d)


def parameter_penalty(n: float, extent: float, sigma_d: float) -> float:
    """Cost of one parameter in :func:`robust_bic`: ``max(ln n, 2 ln(L / σ_d))``.

    ``ln n`` is the BIC term; ``2 ln(L / σ_d)`` (L the extent of the data [m])
    is the geometric MDL term (Kanatani), the cost of stating a parameter to
    the precision the noise allows. The larger one applies, so a curvature
    that is barely significant (a plane seen along a ring fitted by a sphere
    of 30 m) does not win by chance.
    """
    geometric = 2.0 * math.log(max(extent / sigma_d, 1.0))
    return max(math.log(max(n, 1.0)), geometric)


def _data_extent(x: NDArray[np.float64]) -> float:
    """Bounding-box diagonal [m] (of a stride sample for large inputs)."""
    probe = x[:: max(1, x.shape[0] // 8192)]
    return float(np.linalg.norm(probe.max(axis=0) - probe.min(axis=0)))
