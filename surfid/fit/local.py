"""Local (minimal) parametrisations of the primitives and their Jacobians.

Refinement, RANSAC's local optimisation and the Cramér–Rao bound all work in a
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

from ..geometry import Cylinder, Plane, Primitive, Sphere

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
    return p[:, 0] * v[0] + p[:, 1] * v[1] + p[:, 2] * v[2]


def to_frame(x: NDArray[np.float64], frame: NDArray[np.float64]) -> NDArray[np.float64]:
    """Coordinates (n, 3) of points ``x`` (n, 3) [m] in ``frame`` (4, 4)."""
    w = x - frame[:3, 3]
    r = frame[:3, :3]
    return np.stack([_dot(w, r[:, 0]), _dot(w, r[:, 1]), _dot(w, r[:, 2])], axis=1)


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
    >>> from surfid.geometry import Plane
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
    raise TypeError(f"model: expected Plane, Cylinder or Sphere, got {type(model).__name__}")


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
    by sigma² of each and add to get the Gauss–Newton system.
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
        a = model.axis_direction
        w = x - model.axis_point
        wa = _dot(w, a)
        rad = w - wa[:, None] * a
        h = np.sqrt(np.einsum("ij,ij->i", rad, rad))
        d = h - model.radius
        if n is None:
            return d, None
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.einsum("ij,ij->i", n, rad) / h
        return d, np.nan_to_num(cos, nan=-1.0)
    w = x - model.center
    g = np.sqrt(np.einsum("ij,ij->i", w, w))
    d = g - model.radius
    if n is None:
        return d, None
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("ij,ij->i", n, w) / g
    return d, np.nan_to_num(cos, nan=-1.0)


def cost_terms(
    model: Primitive,
    x: NDArray[np.float64],
    n: NDArray[np.float64],
    w: NDArray[np.float64],
) -> tuple[float, float]:
    """``Σ w d²`` [m²] and ``Σ w |n_obs - n_model|²`` for unit normals."""
    d, cos = residuals(model, x, n)
    s_n = 0.0 if cos is None else float(np.sum(w * (2.0 - 2.0 * cos)))
    return float(np.sum(w * d * d)), s_n


def normal_equations(
    model: Primitive,
    frame: NDArray[np.float64],
    x: NDArray[np.float64],
    n: NDArray[np.float64] | None,
    w: NDArray[np.float64],
) -> NormalEquations:
    """Gauss–Newton sums at ``theta = 0`` of ``model`` in ``frame``.

    ``frame`` must be centred on the model (``model.frame(...)``). With
    ``n`` None only the Jacobians are needed (residual terms are zero), as for
    the Cramér–Rao bound at the true surface points.
    """
    loc = to_frame(x, frame)
    u, v, z = loc[:, 0], loc[:, 1], loc[:, 2]
    nl = None if n is None else vectors_to_frame(n, frame)
    sw = float(np.sum(w))
    if isinstance(model, Plane):
        jd = np.stack([u, v, -np.ones_like(u)], axis=1)
        d = z
        h_n = np.diag([sw, sw, 0.0])
        if nl is None:
            g_n, s_n = np.zeros(3), 0.0
        else:
            g_n = -np.array([np.sum(w * nl[:, 0]), np.sum(w * nl[:, 1]), 0.0])
            s_n = float(np.sum(w * (2.0 - 2.0 * nl[:, 2])))
        return _assemble(jd, d if nl is not None else None, w, h_n, g_n, s_n)
    if isinstance(model, Cylinder):
        h = np.sqrt(u * u + v * v)
        h1, h2 = u / h, v / h
        jd = np.stack([-z * h1, -z * h2, -h1, -h2, -np.ones_like(u)], axis=1)
        d = h - model.radius
        # normal Jacobian J_n = -dĥ/dθ in the orthonormal basis (t̂, e3),
        # t̂ = (-ĥ2, ĥ1, 0) the direction around the axis
        zeros = np.zeros_like(u)
        jt = -np.stack([z * h2 / h, -z * h1 / h, h2 / h, -h1 / h, zeros], axis=1)
        je = -np.stack([-h1, -h2, zeros, zeros, zeros], axis=1)
        h_n = _gram(jt, w) + _gram(je, w)
        if nl is None:
            g_n, s_n = np.zeros(5), 0.0
        else:
            r_t = -nl[:, 0] * h2 + nl[:, 1] * h1
            r_e = nl[:, 2]
            g_n = _gvec(jt, r_t, w) + _gvec(je, r_e, w)
            cos = nl[:, 0] * h1 + nl[:, 1] * h2
            s_n = float(np.sum(w * (2.0 - 2.0 * cos)))
        return _assemble(jd, d if nl is not None else None, w, h_n, g_n, s_n)
    g = np.sqrt(u * u + v * v + z * z)
    gh = loc / g[:, None]
    jd = np.concatenate([-gh, -np.ones((u.size, 1))], axis=1)
    d = g - model.radius
    # J_n[:, j] = (e_j - ĝ_j ĝ) / g for the centre; zero for the radius
    wg = w / (g * g)
    h_c = np.diag(np.full(3, np.sum(wg))) - _gram(gh, wg)
    h_n = np.zeros((4, 4))
    h_n[:3, :3] = h_c
    if nl is None:
        g_n, s_n = np.zeros(4), 0.0
    else:
        cos = np.einsum("ij,ij->i", nl, gh)
        proj = (nl - cos[:, None] * gh) / g[:, None]  # J_nᵀ r_n per point
        g_n = np.append(np.sum(w[:, None] * proj, axis=0), 0.0)
        s_n = float(np.sum(w * (2.0 - 2.0 * cos)))
    return _assemble(jd, d if nl is not None else None, w, h_n, g_n, s_n)


def _gram(j: NDArray[np.float64], w: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.einsum("ni,nj->ij", j * w[:, None], j)


def _gvec(
    j: NDArray[np.float64], r: NDArray[np.float64], w: NDArray[np.float64]
) -> NDArray[np.float64]:
    return np.sum(j * (w * r)[:, None], axis=0)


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
