"""The model-selection criterion: a robust BIC with a geometric parameter penalty.

:func:`robust_bic` scores a model on points and normals with an inlier +
uniform likelihood and charges each parameter :func:`parameter_penalty`.
Conventions are in ``docs/fitting.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import check_inputs, check_thresholds
from .local import residuals
from .primitives import Primitive

__all__ = ["parameter_penalty", "robust_bic"]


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
    return _robust_bic(model, x, n, w, sigma_d=float(sigma_d), sigma_n=float(sigma_n),
                       td=td, ta=ta)


def _robust_bic(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
    sigma_d: float,
    sigma_n: float,
    td: float,
    ta: float,
) -> float:
    d, cos = residuals(model, x, n)
    return _bic_from_residuals(
        model.n_params, d, cos, w, sigma_d=sigma_d, sigma_n=sigma_n, td=td, ta=ta,
        extent=_data_extent(x),
    )


def _bic_from_residuals(
    k: int,
    d: NDArray[np.float64],
    cos: NDArray[np.float64],
    w: NDArray[np.float64],
    *,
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
