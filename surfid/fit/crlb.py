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
from .local import PARAM_NAMES, grouped_stderr, normal_equations
from .primitives import Primitive
from .uncertainty import _inverse

__all__ = ["CramerRaoBound", "crlb", "perturb_normals", "probing_crlb"]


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
    >>> from surfid.fit.primitives import Plane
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


def probing_crlb(
    model: Primitive,
    points: ArrayLike,
    normals: ArrayLike,
    rotations: ArrayLike,
    normal_force: ArrayLike,
    times: ArrayLike,
    *,
    force_sigma: float,
    spring_constant: float,
    push: ArrayLike,
    sliding: ArrayLike | None = None,
    sliding_direction: ArrayLike | None = None,
    free_times: ArrayLike | None = None,
    drift_nodes: ArrayLike | None = None,
    drift_prior: ArrayLike | None = None,
    frame: ArrayLike | None = None,
) -> CramerRaoBound:
    """Cramér-Rao bound of a surface probed through a force sensor with a drifting offset.

    The measurement model is that of a spring-mounted probe read by a
    force/torque sensor (the simulator's, ``docs/simulator.md``), written in
    the sensor's own noise: each contact sample i reads the force
    ``F_S + b(t_i) + e_i`` in S, ``e_i ~ N(0, force_sigma² I₃)`` white and
    ``b(t)`` the offset's drift. The reading gives two observations of the
    surface:

    - the contact point, through the spring compression ``-Fz_S / k``: the
      offset and noise on z_S move it by ``(e_z + b_z) / k`` along the spring's
      push direction ``p_i`` (base axes), i.e. its orthogonal distance by
      ``(p_i . n_i)(e_z + b_z) / k``;
    - the normal, the friction-free force direction: the part of
      ``R_i (e + b)`` across ``n_i`` over ``|F_i|`` (two tangential
      components); only where the probe slides (``sliding``), where the
      friction direction is known. The friction coefficient, unknown, turns
      those normals along the sliding direction: one nuisance parameter.

    Both are linear in ``e_i``, ``y_i = A_i e_i`` (3 x 3, invertible where the
    probe slides, one row elsewhere), so the information of sample i is
    ``G_iᵀ (force_sigma² A_i A_iᵀ)⁻¹ G_i`` with ``G_i`` the derivatives of
    ``y_i`` with respect to the surface's local parameters (central
    differences of the exact distance and normal, :mod:`surfid.fit.local`),
    the drift and the friction coefficient; the drift enters like the noise,
    ``∂y_i/∂b = A_i``. The drift is piecewise linear in time through
    ``drift_nodes`` (one value per node and force axis); free-air samples
    (``free_times``) read ``b(t) + e`` directly; ``drift_prior`` is the
    drift's covariance at the nodes (the same for each axis, e.g.
    :meth:`surfid.sim.SensorNoise.drift_covariance`), added as prior
    information (a hybrid bound). The bound of the surface parameters is the
    surface block of the inverse of the whole information: the Schur
    complement, i.e. with the drift and the friction estimated.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        The true surface.
    points, normals : array-like, shape (n, 3)
        True contact points [m] and outward unit normals of the contact samples.
    rotations : array-like, shape (n, 3, 3)
        Sensor-to-base rotations.
    normal_force : array-like, shape (n,)
        Magnitude of the contact force [N].
    times : array-like, shape (n,)
        [s].
    force_sigma : float
        White force noise per axis and sample [N].
    spring_constant : float
        [N/m].
    push : array-like, shape (3,)
        Displacement of the ball centre in S per metre of compression.
    sliding : array-like of bool, shape (n,), optional
        Samples whose normal is observed (default all).
    sliding_direction : array-like, shape (n, 3), optional
        Unit sliding directions; given, the friction coefficient is a
        nuisance parameter.
    free_times : array-like, shape (m,), optional
        Times [s] of the free-air samples.
    drift_nodes : array-like, shape (q,), optional
        Node times [s] of the drift; None: no drift (a known offset).
    drift_prior : array-like, shape (q, q), optional
        Prior covariance [N²] of the drift at the nodes; None: no prior.
    frame : array-like, shape (4, 4), optional
        Frame of the local parameters; default ``model.frame(points)``.

    Returns
    -------
    CramerRaoBound
        ``fisher`` is the surface block's effective information (the Schur
        complement).
    """
    from .local import local_parameters, model_from_local, residuals

    x = as_finite(as_points(points, "points"), "points").reshape(-1, 3)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    rot = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    fn = np.asarray(normal_force, dtype=np.float64).reshape(-1)
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    n = x.shape[0]
    for name, arr, shape in (("normals", nrm, (n, 3)), ("rotations", rot, (n, 3, 3)),
                             ("normal_force", fn, (n,)), ("times", t, (n,))):
        if arr.shape != shape:
            raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    slide = np.ones(n, bool) if sliding is None else np.asarray(sliding, bool).reshape(-1)
    f = model.frame(x) if frame is None else np.asarray(frame, dtype=np.float64)
    kind = model.kind
    base = local_parameters(model, f)
    k = base.size
    # derivatives of the distance and of the model normal at the points
    jd = np.zeros((n, k))
    jn = np.zeros((n, 3, k))
    h = 1e-6
    for j in range(k):
        th1, th2 = base.copy(), base.copy()
        th1[j] += h
        th2[j] -= h
        m1, m2 = model_from_local(kind, th1, f), model_from_local(kind, th2, f)
        jd[:, j] = (residuals(m1, x, nrm)[0] - residuals(m2, x, nrm)[0]) / (2 * h)
        jn[:, :, j] = (m1.normal_at(x) - m2.normal_at(x)) / (2 * h)
    # tangent basis at each point
    ref = np.where(np.abs(nrm[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    t1 = np.cross(nrm, ref)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(nrm, t1)
    p_base = np.einsum("nij,j->ni", rot, np.asarray(push, float))
    # A_i: rows (distance, t1, t2) per unit of force error in S
    a = np.zeros((n, 3, 3))
    a[:, 0, 2] = np.einsum("ni,ni->n", p_base, nrm) / spring_constant
    a[:, 1] = np.einsum("ni,nij->nj", t1, rot) / fn[:, None]
    a[:, 2] = np.einsum("ni,nij->nj", t2, rot) / fn[:, None]
    # G_i for the surface: the distance and the tangential normal components
    g_th = np.zeros((n, 3, k))
    g_th[:, 0] = jd
    g_th[:, 1] = np.einsum("ni,nik->nk", t1, jn)
    g_th[:, 2] = np.einsum("ni,nik->nk", t2, jn)
    mu_cols = 0
    if sliding_direction is not None:
        s = np.asarray(sliding_direction, float).reshape(n, 3)
        g_mu = np.stack([np.zeros(n), np.einsum("ni,ni->n", t1, s),
                         np.einsum("ni,ni->n", t2, s)], axis=1)[:, :, None]
        g_th = np.concatenate([g_th, g_mu], axis=2)
        mu_cols = 1
    if drift_nodes is not None:
        nodes = np.asarray(drift_nodes, float).reshape(-1)
        phi = _hat(t, nodes)  # (n, q)
        q = nodes.size
    else:
        nodes = np.zeros(0)
        phi = np.zeros((n, 0))
        q = 0
    p_dim = k + mu_cols + 3 * q
    info = np.zeros((p_dim, p_dim))
    var = float(force_sigma) ** 2
    # sliding samples: whitened rows A_i⁻¹ G_i (the drift rows become phi ⊗ I)
    s_idx = np.flatnonzero(slide)
    if s_idx.size:
        a_inv = np.linalg.inv(a[s_idx])
        wth = np.einsum("nij,njk->nik", a_inv, g_th[s_idx])  # (ns, 3, k+mu)
        rows = np.zeros((s_idx.size, 3, p_dim))
        rows[:, :, :k + mu_cols] = wth
        for ax in range(3):
            rows[:, ax, k + mu_cols + ax * q:k + mu_cols + (ax + 1) * q] = phi[s_idx]
        r2 = rows.reshape(-1, p_dim)
        info += np.einsum("ip,iq->pq", r2, r2) / var
    # other contact samples: the distance only, noise (a_d . e)
    o_idx = np.flatnonzero(~slide)
    if o_idx.size:
        ad = a[o_idx, 0]  # (no, 3)
        sd2 = var * np.einsum("ni,ni->n", ad, ad)
        rows = np.zeros((o_idx.size, p_dim))
        rows[:, :k] = jd[o_idx]
        for ax in range(3):
            rows[:, k + mu_cols + ax * q:k + mu_cols + (ax + 1) * q] = ad[:, ax:ax + 1] * phi[o_idx]
        info += np.einsum("ip,iq,i->pq", rows, rows, 1.0 / sd2)
    if q:
        if free_times is not None:
            pf = _hat(np.asarray(free_times, float).reshape(-1), nodes)
            blk = pf.T @ pf / var
            for ax in range(3):
                sl = slice(k + mu_cols + ax * q, k + mu_cols + (ax + 1) * q)
                info[sl, sl] += blk
        if drift_prior is not None:
            prec = np.linalg.inv(np.asarray(drift_prior, float).reshape(q, q))
            for ax in range(3):
                sl = slice(k + mu_cols + ax * q, k + mu_cols + (ax + 1) * q)
                info[sl, sl] += prec
    # the surface block of the inverse, after scaling to a unit diagonal
    dg = np.sqrt(np.maximum(np.diag(info), 1e-300))
    full = np.linalg.inv(info / np.outer(dg, dg)) / np.outer(dg, dg)
    cov = 0.5 * (full[:k, :k] + full[:k, :k].T)
    names = PARAM_NAMES[kind]
    return CramerRaoBound(
        kind=kind, param_names=names, frame=f, fisher=np.linalg.inv(cov), covariance=cov,
        stderr={name: float(np.sqrt(cov[j, j])) for j, name in enumerate(names)},
    )


def _hat(t: NDArray[np.float64], nodes: NDArray[np.float64]) -> NDArray[np.float64]:
    """Piecewise-linear interpolation weights (n, q) at times t through node times
    (constant beyond the ends)."""
    q = nodes.size
    out = np.zeros((t.size, q))
    if q == 1:
        out[:, 0] = 1.0
        return out
    tc = np.clip(t, nodes[0], nodes[-1])
    j = np.clip(np.searchsorted(nodes, tc, side="right") - 1, 0, q - 2)
    a = (tc - nodes[j]) / (nodes[j + 1] - nodes[j])
    rows = np.arange(t.size)
    out[rows, j] = 1.0 - a
    out[rows, j + 1] += a
    return out
