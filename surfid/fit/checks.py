"""Input checks shared by the fitters, and the inlier classification.

:func:`check_inputs` and :func:`check_thresholds` validate what the public
fitters are given (points, normals, weights; the inlier thresholds);
:func:`classify` is the two-threshold inlier test. Conventions are in
``docs/fitting.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_finite, as_points
from .local import residuals
from .primitives import Primitive

__all__ = ["check_inputs", "check_thresholds", "classify"]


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
