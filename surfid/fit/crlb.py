"""Cramér-Rao lower bound of the surface parameters, and the noise model.

Noise model (the one the refinement assumes and the tests simulate):

- positions: ``x_obs = x + e``, ``e ~ N(0, sigma_d² I₃)`` [m]; only the
  component along the surface normal matters to first order, so each point
  gives one distance observation of variance ``sigma_d²``;
- normals: ``n_obs = exp([ω]x) n``, a rotation by ``ω ~ N(0, sigma_n² I₃)``
  [rad] (:func:`perturb_normals`). The component of ``ω`` along ``n`` does
  nothing, so the normal error has two independent tangential components of
  standard deviation ``sigma_n``; the angle between ``n_obs`` and ``n`` is
  Rayleigh distributed with scale ``sigma_n`` (RMS ``√2 sigma_n``).

The Fisher information of the local parameters (:mod:`surfid.fit.local`) is
then ``Σ w J_dᵀ J_d / sigma_d² + Σ w J_nᵀ J_n / sigma_n²`` at the true surface
points, and its inverse is the bound. The coupling of the tangential position
error into the model normal (of relative size ``(sigma_d κ / sigma_n)²`` for
curvature κ) is neglected; it is below 1 % for the cases in the docs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_finite, as_points
from ..geometry import Primitive
from .local import PARAM_NAMES, grouped_stderr, normal_equations
from .result import _inverse

__all__ = ["CramerRaoBound", "crlb", "perturb_normals"]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CramerRaoBound:
    """Lower bound on the covariance of unbiased estimates of a surface.

    Attributes
    ----------
    kind : str
    param_names : tuple of str
        Local parameter names (``PARAM_NAMES[kind]``).
    frame : ndarray, shape (4, 4)
        Frame of the local parameters.
    fisher : ndarray, shape (k, k)
        Fisher information [1/rad², 1/m²].
    covariance : ndarray, shape (k, k)
        Its inverse (inf where a parameter is not identifiable).
    stderr : mapping of str to float
        Square roots of the diagonal [rad or m].
    """

    kind: str
    param_names: tuple[str, ...]
    frame: NDArray[np.float64]
    fisher: NDArray[np.float64]
    covariance: NDArray[np.float64]
    stderr: Mapping[str, float]

    def __post_init__(self) -> None:
        for name in ("frame", "fisher", "covariance"):
            arr = np.array(getattr(self, name), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "stderr", MappingProxyType(dict(self.stderr)))

    def grouped_stderr(self) -> dict[str, float]:
        """RMS bound of each parameter group (axis angle, axis position, ...)."""
        return grouped_stderr(self.kind, self.covariance)


def crlb(
    model: Primitive,
    points: ArrayLike,
    *,
    sigma_d: float,
    sigma_n: float | None = None,
    frame: ArrayLike | None = None,
    weights: ArrayLike | None = None,
) -> CramerRaoBound:
    """Cramér-Rao bound of the local parameters of ``model``.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        The true surface.
    points : array-like, shape (n, 3)
        The true probed surface points [m] (noise-free).
    sigma_d : float
        Position noise per axis [m].
    sigma_n : float, optional
        Normal noise per tangent axis [rad] (see the module docstring). If
        None the normals are taken as not measured (positions only).
    frame : array-like, shape (4, 4), optional
        Frame of the local parameters; default ``model.frame(points)``, the
        frame :func:`~surfid.fit.refine.refine` reports in.
    weights : array-like, shape (n,), optional
        Relative information per point (default 1).

    Returns
    -------
    bound : CramerRaoBound

    Examples
    --------
    Plane offset from N points: ``sigma_d / sqrt(N)``.

    >>> import numpy as np
    >>> from surfid.geometry import Plane
    >>> pts = np.array([[x, y, 0.0] for x in (-1, 1) for y in (-1, 1)]) * 0.1
    >>> b = crlb(Plane(normal=[0, 0, 1], offset=0.0), pts, sigma_d=1e-3)
    >>> round(b.stderr["offset"], 9), round(b.stderr["tilt_x"], 9)
    (0.0005, 0.005)
    """
    x = as_finite(as_points(points, "points"), "points").reshape(-1, 3)
    sd = float(sigma_d)
    if not sd > 0.0:
        raise ValueError(f"sigma_d: expected a value > 0 [m], got {sigma_d!r}")
    w = (
        np.ones(x.shape[0])
        if weights is None
        else np.asarray(weights, dtype=np.float64)
    )
    if w.shape != (x.shape[0],):
        raise ValueError(f"weights: expected shape ({x.shape[0]},), got {w.shape}")
    f = model.frame(x) if frame is None else np.asarray(frame, dtype=np.float64)
    if f.shape != (4, 4):
        raise ValueError(f"frame: expected shape (4, 4), got {f.shape}")
    eq = normal_equations(model, f, x, None, w)
    fisher = eq.h_d / sd**2
    if sigma_n is not None:
        sn = float(sigma_n)
        if not sn > 0.0:
            raise ValueError(f"sigma_n: expected a value > 0 [rad], got {sigma_n!r}")
        fisher = fisher + eq.h_n / sn**2
    cov = _inverse(fisher)
    names = PARAM_NAMES[model.kind]
    return CramerRaoBound(
        kind=model.kind,
        param_names=names,
        frame=f,
        fisher=fisher,
        covariance=cov,
        stderr={name: float(np.sqrt(cov[j, j])) for j, name in enumerate(names)},
    )


def perturb_normals(
    normals: ArrayLike, sigma_n: float, rng: np.random.Generator | int | None = None
) -> NDArray[np.float64]:
    """Rotate each unit normal by a random rotation vector ``ω ~ N(0, sigma_n² I₃)``.

    Parameters
    ----------
    normals : array-like, shape (n, 3)
        Unit normals.
    sigma_n : float
        Per-axis standard deviation of the rotation vector [rad]; each of the
        two tangential error components then has this standard deviation.
    rng : numpy.random.Generator, int or None, optional

    Returns
    -------
    perturbed : ndarray, shape (n, 3)
        Unit normals.

    Examples
    --------
    >>> import numpy as np
    >>> n = perturb_normals(np.tile([0.0, 0.0, 1.0], (20000, 1)), 0.05, rng=0)
    >>> bool(abs(np.sqrt(np.mean(n[:, 0] ** 2)) - 0.05) < 2e-3)
    True
    """
    n = as_points(normals, "normals").reshape(-1, 3)
    gen = np.random.default_rng(rng)
    omega = gen.normal(0.0, float(sigma_n), n.shape)
    theta = np.sqrt(np.einsum("ij,ij->i", omega, omega))
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(theta[:, None] > 0.0, omega / theta[:, None], 0.0)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    kn = np.einsum("ij,ij->i", k, n)[:, None]
    out = n * c + np.cross(k, n) * s + k * kn * (1.0 - c)
    return out / np.linalg.norm(out, axis=1, keepdims=True)
