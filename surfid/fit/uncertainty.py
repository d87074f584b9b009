"""Covariance of the local parameters, its coverage diagnostics and the probed extent.

:func:`uncertainty` turns the normal equations at the optimum into the
covariance (a sandwich with the observed residual variances) and flags the
parameters the probed region fixes poorly (:data:`ENTANGLEMENT_LIMIT`,
:data:`NORMALS_ONLY_LIMIT`); :func:`_extent` describes the probed region.
Conventions are in ``docs/fitting.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .local import PARAM_NAMES, NormalEquations, frame_columns
from .primitives import Cylinder, Plane, Primitive

__all__ = ["ENTANGLEMENT_LIMIT", "NORMALS_ONLY_LIMIT", "uncertainty"]

#: marginal / conditional standard-error ratio above which a parameter is
#: flagged (it is strongly entangled with others by the probed region)
ENTANGLEMENT_LIMIT = 10.0
#: a parameter is flagged when quartering the normals' information (doubling
#: sigma_n) would grow its standard error by more than this factor: the
#: normals then carry at least 2/3 of its information (a parameter known only
#: through the normals gives 2)
NORMALS_ONLY_LIMIT = math.sqrt(2.0)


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
