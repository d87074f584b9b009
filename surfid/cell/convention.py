"""Object-frame conventions of the identified surfaces (see :mod:`surfid.cell.frames`).

:func:`frame_axes` places a frame on a plane, cylinder or sphere by the
conventions of ``docs/fit.md``; :data:`FREE_AXES` names the degrees of freedom
the convention fixes rather than the measurement; :func:`rotation_vector` and
:func:`pose_delta` express one frame relative to another.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.fit.primitives import Cylinder, Plane, Primitive, Sphere

__all__ = ["AXES", "FREE_AXES", "frame_axes", "pose_delta", "rotation_vector"]

AXES = ("x", "y", "z", "rx", "ry", "rz")
FREE_AXES: dict[str, tuple[str, ...]] = {
    "plane": ("x", "y", "rz"),
    "cylinder": ("z", "rz"),
    "sphere": ("rx", "ry", "rz"),
}
"""Frame degrees of freedom fixed by convention rather than measured, per kind."""


def _canonical_sign(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return -v if v[int(np.argmax(np.abs(v)))] < 0.0 else v


def _perpendicular(z: NDArray[np.float64]) -> NDArray[np.float64]:
    k = int(np.argmin(np.abs(z)))
    e = np.zeros(3)
    e[k] = 1.0
    x = e - z[k] * z
    return x / np.linalg.norm(x)


def _frame(origin, x, z) -> NDArray[np.float64]:
    x = x - (x @ z) * z
    x = x / np.linalg.norm(x)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, np.cross(z, x), z, origin
    return out


def _principal_direction(points: NDArray[np.float64],
                         z: NDArray[np.float64]) -> NDArray[np.float64]:
    c = points - points.mean(axis=0)
    c = c - np.outer(c @ z, z)
    if points.shape[0] < 2 or not np.any(np.abs(c) > 0.0):
        return _perpendicular(z)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    x = vt[0] - (vt[0] @ z) * z
    norm = float(np.linalg.norm(x))
    return _canonical_sign(x / norm) if norm > 1e-12 else _perpendicular(z)


def frame_axes(
    model: Primitive,
    points: ArrayLike,
    *,
    principal: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Object frame (4, 4) of ``model`` by the conventions of the module docstring.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        The identified primitive (base frame, SI).
    points : array-like, shape (n, 3) or (3,)
        Probed points [m] (the inliers) or just their centroid.
    principal : array-like, shape (3,), optional
        In-plane reference direction for a plane's x axis; by default the
        principal direction of ``points``. (Kept fixed when propagating
        uncertainties.)

    Returns
    -------
    object2base : ndarray, shape (4, 4)

    Examples
    --------
    >>> from surfid.fit.primitives import Plane
    >>> pts = [[0.0, 0.0, 0.1], [0.0, 0.2, 0.1], [0.01, 0.1, 0.1]]
    >>> f = frame_axes(Plane(normal=[0, 0, 1], offset=0.1), pts)
    >>> (np.round(f[:3, 0], 2) + 0.0).tolist(), np.round(f[:3, 3], 3).tolist()
    ([0.0, 1.0, 0.0], [0.003, 0.1, 0.1])
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    c = p.mean(axis=0)
    if isinstance(model, Plane):
        z = model.normal
        origin = c - (z @ c - model.offset) * z
        if principal is None:
            x = _principal_direction(p, z)
        else:
            x = np.asarray(principal, dtype=np.float64)
            if abs(float(np.linalg.norm(x - (x @ z) * z))) < 1e-9:
                x = _perpendicular(z)
        return _frame(origin, x, z)
    if isinstance(model, Cylinder):
        z = model.axis_direction
        origin = model.axis_point + ((c - model.axis_point) @ z) * z
        radial = c - origin
        x = radial if np.linalg.norm(radial) > 1e-9 * model.radius else _perpendicular(z)
        return _frame(origin, x / np.linalg.norm(x), z)
    if isinstance(model, Sphere):
        out = np.eye(4)
        out[:3, 3] = model.center
        return out
    raise TypeError(f"model: expected Plane, Cylinder or Sphere, got {type(model).__name__}")


def rotation_vector(r: ArrayLike) -> NDArray[np.float64]:
    """Axis-angle vector [rad] (3,) of a rotation matrix (3, 3).

    Examples
    --------
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> np.round(rotation_vector([[c, -s, 0], [s, c, 0], [0, 0, 1]]), 12).tolist()
    [0.0, 0.0, 0.3]
    """
    r = np.asarray(r, dtype=np.float64)
    cos = float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-8:
        return 0.5 * w
    if math.pi - angle < 1e-6:
        # near 180 degrees: axis from the symmetric part
        k = int(np.argmax(np.diag(r)))
        axis = (r[:, k] + np.eye(3)[k]) / math.sqrt(2.0 * (1.0 + r[k, k]))
        return angle * axis
    return angle / (2.0 * math.sin(angle)) * w


def pose_delta(ref: NDArray[np.float64], other: NDArray[np.float64]) -> NDArray[np.float64]:
    """(6,) position and rotation of ``other`` relative to ``ref``, in ref's axes."""
    r = ref[:3, :3]
    dp = r.T @ (other[:3, 3] - ref[:3, 3])
    return np.concatenate([dp, rotation_vector(r.T @ other[:3, :3])])
