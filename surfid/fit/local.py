"""Local (minimal) parametrisations of the primitives and their Jacobians.

Refinement, RANSAC's local optimisation and the Cramér-Rao bound all work in a
small parameter vector ``theta`` defined relative to an object frame ``F``
(4, 4) whose origin lies on the model (see ``docs/fitting.md``):

========  ===========================================  =========================
kind      parameters (frame axes x, y, z = F[:3, :3])  model at ``theta``
========  ===========================================  =========================
plane     tilt_x, tilt_y [rad], offset [m]             n = R [tx, ty, 1] / |.|,
                                                       d(x) = n·(x - o) - offset
cylinder  tilt_x, tilt_y [rad], shift_x, shift_y,      a = R [tx, ty, 1] / |.|,
          radius [m]                                   axis through o + R [sx, sy, 0]
sphere    center_x, center_y, center_z, radius [m]     c = o + R [cx, cy, cz]
========  ===========================================  =========================

The tilts are small rotations of the normal (plane) or axis (cylinder) towards
the frame's x and y axes. Residuals per point are the orthogonal distance
``d`` [m] and the normal deviation ``n_obs - n_model`` (3 components, two of
them informative) [rad, small-angle]. All reductions are numpy sums (no BLAS
calls), so results do not depend on the number of threads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .primitives import Cylinder, Plane, Primitive, Sphere

__all__ = [
    "PARAM_GROUPS",
    "PARAM_NAMES",
    "NormalEquations",
    "grouped_stderr",
    "local_parameters",
    "model_from_local",
]

PARAM_NAMES: dict[str, tuple[str, ...]] = {
    "plane": ("tilt_x", "tilt_y", "offset"),
    "cylinder": ("tilt_x", "tilt_y", "shift_x", "shift_y", "radius"),
    "sphere": ("center_x", "center_y", "center_z", "radius"),
}
"""Names of the local parameters of each kind, in covariance order."""

PARAM_GROUPS: dict[str, dict[str, tuple[str, ...]]] = {
    "plane": {"normal": ("tilt_x", "tilt_y"), "offset": ("offset",)},
    "cylinder": {
        "axis": ("tilt_x", "tilt_y"),
        "axis_position": ("shift_x", "shift_y"),
        "radius": ("radius",),
    },
    "sphere": {"center": ("center_x", "center_y", "center_z"), "radius": ("radius",)},
}
"""Physical groups of local parameters: an angle [rad] or a length [m] each."""


def _dot(p: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise dot of (n, 3) with a (3,) vector, without BLAS."""
    return np.einsum("ij,j->i", p, v)


def frame_columns(
    x: NDArray[np.float64], frame: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Coordinates u, v, z (each (n,)) of points ``x`` (n, 3) [m] in ``frame``."""
    r, o = frame[:3, :3], frame[:3, 3]
    return tuple(_dot(x, r[:, k]) - float(o @ r[:, k]) for k in range(3))  # type: ignore[return-value]


def to_frame(x: NDArray[np.float64], frame: NDArray[np.float64]) -> NDArray[np.float64]:
    """Coordinates (n, 3) of points ``x`` (n, 3) [m] in ``frame`` (4, 4)."""
    return np.stack(frame_columns(x, frame), axis=1)


def vectors_to_frame(
    v: NDArray[np.float64], frame: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Components (n, 3) of free vectors ``v`` (n, 3) in ``frame`` axes."""
    r = frame[:3, :3]
    return np.stack([_dot(v, r[:, 0]), _dot(v, r[:, 1]), _dot(v, r[:, 2])], axis=1)


def local_parameters(model: Primitive, frame: np.ndarray) -> NDArray[np.float64]:
    """Local parameters of ``model`` relative to ``frame`` (the inverse of
    :func:`model_from_local`).

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        The model to express.
    frame : ndarray, shape (4, 4)
        Reference frame, typically ``truth.frame(points)``.

    Returns
    -------
    theta : ndarray, shape (k,)
        Values named by ``PARAM_NAMES[model.kind]`` [rad or m]. Relative to the
        frame of the model itself they are all zero, so relative to the frame
        of a reference model they are the estimation errors.

    Examples
    --------
    >>> from surfid.fit.primitives import Plane
    >>> truth = Plane(normal=[0, 0, 1], offset=0.0)
    >>> est = Plane(normal=[0.001, 0, 1], offset=0.0002)
    >>> local_parameters(est, truth.frame()).round(6).tolist()
    [0.001, 0.0, 0.0002]
    """
    r, o = frame[:3, :3], frame[:3, 3]
    if isinstance(model, Plane):
        n = r.T @ model.normal
        return np.array([n[0] / n[2], n[1] / n[2], model.offset - model.normal @ o])
    if isinstance(model, Cylinder):
        a = r.T @ model.axis_direction
        if a[2] < 0.0:
            a = -a
        p = r.T @ (model.axis_point - o)
        q = p - (p[2] / a[2]) * a
        return np.array([a[0] / a[2], a[1] / a[2], q[0], q[1], model.radius])
    if isinstance(model, Sphere):
        c = r.T @ (model.center - o)
        return np.array([c[0], c[1], c[2], model.radius])
    raise TypeError(
        f"model: expected Plane, Cylinder or Sphere, got {type(model).__name__}"
    )


def model_from_local(
    kind: str, theta: NDArray[np.float64], frame: np.ndarray
) -> Primitive:
    """Model at local parameters ``theta`` (k,) relative to ``frame`` (4, 4).

    Raises ``ValueError`` for impossible values (radius <= 0).

    Examples
    --------
    >>> import numpy as np
    >>> model_from_local("sphere", np.array([0.0, 0.0, 0.1, 0.5]), np.eye(4))
    Sphere(center=array([0. , 0. , 0.1]), radius=0.5)
    """
    r, o = frame[:3, :3], frame[:3, 3]
    t = np.asarray(theta, dtype=np.float64)
    if kind == "plane":
        n = r @ np.array([t[0], t[1], 1.0])
        n /= np.linalg.norm(n)
        return Plane(normal=n, offset=float(n @ o + t[2]))
    if kind == "cylinder":
        a = r @ np.array([t[0], t[1], 1.0])
        return Cylinder(
            axis_point=o + r @ np.array([t[2], t[3], 0.0]),
            axis_direction=a,
            radius=float(t[4]),
        )
    if kind == "sphere":
        return Sphere(center=o + r @ t[:3], radius=float(t[3]))
    raise ValueError(f"kind: expected 'plane', 'cylinder' or 'sphere', got {kind!r}")


@dataclass(frozen=True, slots=True)
class NormalEquations:
    """Weighted sums of the linearised problem at ``theta = 0``.

    ``h_d = Σ w J_dᵀ J_d``, ``g_d = Σ w J_dᵀ d``, ``s_d = Σ w d²`` for the
    distances and the same with suffix ``_n`` for the normal residuals; divide
    by sigma² of each and add to get the Gauss-Newton system.
    """

    s_d: float
    s_n: float
    h_d: NDArray[np.float64]
    h_n: NDArray[np.float64]
    g_d: NDArray[np.float64]
    g_n: NDArray[np.float64]


def residuals(
    model: Primitive, x: NDArray[np.float64], n: NDArray[np.float64] | None
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Signed distances (n,) [m] and normal cosines ``n_obs·n_model`` (n,).

    Computed without BLAS; cosines are None when ``n`` is None.
    """
    if isinstance(model, Plane):
        d = _dot(x, model.normal) - model.offset
        return d, (None if n is None else _dot(n, model.normal))
    if isinstance(model, Cylinder):
        a, q = model.axis_direction, model.axis_point  # q·a = 0 (canonical)
        w = x - q
        wa = _dot(w, a)
        h = np.sqrt(np.maximum(np.einsum("ij,ij->i", w, w) - wa * wa, 0.0))
        d = h - model.radius
        if n is None:
            return d, None
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = (np.einsum("ij,ij->i", n, w) - wa * _dot(n, a)) / h
        return d, np.where(h > 0.0, cos, -1.0)
    w = x - model.center
    g = np.sqrt(np.einsum("ij,ij->i", w, w))
    d = g - model.radius
    if n is None:
        return d, None
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("ij,ij->i", n, w) / g
    return d, np.where(g > 0.0, cos, -1.0)


def cost_terms(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
) -> tuple[float, float]:
    """``Σ w d²`` [m²] and ``Σ w |n_obs - n_model|²`` for unit normals."""
    d, cos = residuals(model, x, n)
    # 2 - 2 cos >= 0: a cosine rounded above 1 must not give a negative sum
    s_n = 0.0 if cos is None else float(np.sum(w * np.maximum(2.0 - 2.0 * cos, 0.0)))
    return float(np.sum(w * d * d)), s_n


def normal_equations(
    model: Primitive,
    frame: NDArray[np.float64],
    x: NDArray[np.float64],
    n: NDArray[np.float64] | None,
    w: NDArray[np.float64],
) -> NormalEquations:
    """Gauss-Newton sums at ``theta = 0`` of ``model`` in ``frame``.

    ``frame`` must be centred on the model (``model.frame(...)``). With
    ``n`` None only the Jacobians are needed (residual terms are zero), as for
    the Cramér-Rao bound at the true surface points. Jacobians are built with
    one row per parameter, shape (k, n).
    """
    sw = float(np.sum(w))
    if isinstance(model, Plane):
        return _plane_normal_equations(frame, x, n, w, sw)
    u, v, z = frame_columns(x, frame)
    nl = (
        None
        if n is None
        else np.stack([_dot(n, frame[:3, k]) for k in range(3)], axis=1)
    )
    if isinstance(model, Cylinder):
        h = np.sqrt(u * u + v * v)
        h1, h2 = u / h, v / h
        jd = np.empty((5, u.size))
        jd[0], jd[1], jd[2], jd[3], jd[4] = -z * h1, -z * h2, -h1, -h2, -1.0
        # normal Jacobian J_n = -dĥ/dθ in the orthonormal basis (t̂, e3),
        # t̂ = (-ĥ2, ĥ1, 0) the direction around the axis; the e3 part only
        # involves the tilts
        zh = z / h
        jt = np.empty((5, u.size))
        jt[0], jt[1], jt[2], jt[3], jt[4] = -zh * h2, zh * h1, -h2 / h, h1 / h, 0.0
        je = np.stack([h1, h2])
        h_n = _gram(jt, w)
        h_n[:2, :2] += _gram(je, w)
        if nl is None:
            return _assemble(jd, None, w, h_n, np.zeros(5), 0.0)
        r_t = -nl[:, 0] * h2 + nl[:, 1] * h1
        g_n = _gvec(jt, r_t, w)
        g_n[:2] += _gvec(je, nl[:, 2], w)
        # |n_obs - n_model|² summed from its components, not as 2 - 2 cos:
        # on exact data 2 - 2 cos is round-off, often negative, and a negative
        # residual variance left the whole covariance undetermined
        s_n = float(np.sum(w * ((nl[:, 0] - h1) ** 2 + (nl[:, 1] - h2) ** 2
                                + nl[:, 2] ** 2)))
        return _assemble(jd, h - model.radius, w, h_n, g_n, s_n)
    g = np.sqrt(u * u + v * v + z * z)
    gh = np.stack([u, v, z]) / g  # (3, n) unit directions
    jd = np.empty((4, u.size))
    jd[:3] = -gh
    jd[3] = -1.0
    # J_n[:, j] = (e_j - ĝ_j ĝ) / g for the centre; zero for the radius
    wg = w / (g * g)
    h_n = np.zeros((4, 4))
    h_n[:3, :3] = np.diag(np.full(3, np.sum(wg))) - _gram(gh, wg)
    if nl is None:
        return _assemble(jd, None, w, h_n, np.zeros(4), 0.0)
    nt = nl.T
    cos = nt[0] * gh[0] + nt[1] * gh[1] + nt[2] * gh[2]
    # J_nᵀ r_n per point: (n_obs - cos ĝ) / g
    g_n = np.zeros(4)
    g_n[:3] = np.einsum("in,n->i", nt - cos * gh, w / g)
    # |n_obs - n_model|² from its components (see the cylinder above)
    s_n = float(np.sum(w * np.sum((nt - gh) ** 2, axis=0)))
    return _assemble(jd, g - model.radius, w, h_n, g_n, s_n)


@dataclass(frozen=True, slots=True)
class PlaneMoments:
    """Weighted moments that fix every plane sum: ``Σw``, the weighted
    centroid (3,), the centred scatter ``Σ w (x-c)(x-c)ᵀ`` (3, 3) and
    ``Σ w n`` (3,)."""

    sw: float
    centroid: NDArray[np.float64]
    scatter: NDArray[np.float64]
    normal_sum: NDArray[np.float64]


def plane_moments(
    x: NDArray[np.float64], n: NDArray[np.float64] | None, w: NDArray[np.float64]
) -> PlaneMoments:
    """One pass over the points (n, 3) [m]; ``n`` None gives a zero normal sum."""
    sw = float(np.sum(w))
    c = np.einsum("ij,i->j", x, w) / sw
    xc = np.ascontiguousarray((x - c).T)  # (3, n)
    scatter = np.einsum("in,jn->ij", xc * w, xc)
    nsum = np.zeros(3) if n is None else np.einsum("ij,i->j", n, w)
    return PlaneMoments(sw, c, scatter, nsum)


def plane_equations(frame: NDArray[np.float64], m: PlaneMoments) -> NormalEquations:
    """Plane normal equations from moments: with u, v, z the frame coordinates,
    J_d = [u, v, -1], d = z and J_n = [-e1, -e2, 0]."""
    r, o = frame[:3, :3], frame[:3, 3]
    sw = m.sw
    mu = r.T @ (sw * (m.centroid - o))  # [Σu, Σv, Σz]
    a = r.T @ m.scatter @ r + np.outer(mu, mu) / sw
    h_d = np.array(
        [[a[0, 0], a[0, 1], -mu[0]], [a[0, 1], a[1, 1], -mu[1]], [-mu[0], -mu[1], sw]]
    )
    h_n = np.diag([sw, sw, 0.0])
    nsum = r.T @ m.normal_sum
    g_d = np.array([a[0, 2], a[1, 2], -mu[2]])
    g_n = -np.array([nsum[0], nsum[1], 0.0])
    return NormalEquations(
        float(a[2, 2]), max(float(2.0 * sw - 2.0 * nsum[2]), 0.0), h_d, h_n, g_d, g_n
    )


def plane_cost(model: Plane, m: PlaneMoments) -> tuple[float, float]:
    """``Σ w d²`` and ``Σ w |n_obs - n_model|²`` of a plane, from moments."""
    nn = model.normal
    mean_d = float(nn @ m.centroid) - model.offset
    s_d = float(nn @ m.scatter @ nn) + m.sw * mean_d * mean_d
    # clipped: on exact normals the difference is round-off and may be < 0
    return s_d, max(float(2.0 * m.sw - 2.0 * (nn @ m.normal_sum)), 0.0)


def _plane_normal_equations(
    frame: NDArray[np.float64],
    x: NDArray[np.float64],
    n: NDArray[np.float64] | None,
    w: NDArray[np.float64],
    sw: float,
) -> NormalEquations:
    eq = plane_equations(frame, plane_moments(x, n, w))
    if n is None:
        return NormalEquations(0.0, 0.0, eq.h_d, eq.h_n, np.zeros(3), np.zeros(3))
    return eq


def _gram(j: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    """``Σ_n w_n j[:, n] j[:, n]ᵀ`` for ``j`` of shape (k, n)."""
    return np.einsum("in,jn->ij", j * w, j)


def _gvec(
    j: NDArray[np.float64], r: NDArray[np.float64], w: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``Σ_n w_n r_n j[:, n]`` for ``j`` of shape (k, n)."""
    return np.einsum("in,n->i", j, w * r)


def _assemble(
    jd: NDArray[np.float64],
    d: NDArray[np.float64] | None,
    w: NDArray[np.float64],
    h_n: NDArray[np.float64],
    g_n: NDArray[np.float64],
    s_n: float,
) -> NormalEquations:
    h_d = _gram(jd, w)
    if d is None:
        return NormalEquations(0.0, 0.0, h_d, h_n, np.zeros(h_d.shape[0]), g_n)
    return NormalEquations(
        float(np.sum(w * d * d)), s_n, h_d, h_n, _gvec(jd, d, w), g_n
    )


def grouped_stderr(kind: str, covariance: NDArray[np.float64]) -> dict[str, float]:
    """Root of the summed variances of each group in ``PARAM_GROUPS[kind]``.

    Parameters
    ----------
    kind : {"plane", "cylinder", "sphere"}
    covariance : ndarray, shape (k, k)
        Covariance of the local parameters ``PARAM_NAMES[kind]``.

    Returns
    -------
    stderr : dict of str to float
        RMS error [rad] of the normal or axis angle, [m] of the offset,
        axis position, centre and radius.

    Examples
    --------
    >>> import numpy as np
    >>> grouped_stderr("sphere", np.diag([1.0, 4.0, 4.0, 9.0]))
    {'center': 3.0, 'radius': 3.0}
    """
    names = PARAM_NAMES[kind]
    out = {}
    for group, members in PARAM_GROUPS[kind].items():
        idx = [names.index(m) for m in members]
        out[group] = float(np.sqrt(np.sum(np.diag(covariance)[idx])))
    return out
