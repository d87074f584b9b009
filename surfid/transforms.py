"""Rotation helpers: quaternions (x, y, z, w order, as in ROS) and rotation matrices."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Shepperd's cases, by the largest of (4 w^2, 4 x^2, 4 y^2, 4 z^2) - 1 =
# (trace, m00 - m11 - m22, m11 - m00 - m22, m22 - m00 - m11): the component
# computed as s / 4 (s = 2 sqrt(1 + that term)), then for the other three
# (component, a, b, sign): (m[a] + sign * m[b]) / s
_SHEPPERD = (
    (3, ((0, (2, 1), (1, 2), -1), (1, (0, 2), (2, 0), -1), (2, (1, 0), (0, 1), -1))),
    (0, ((1, (0, 1), (1, 0), 1), (2, (0, 2), (2, 0), 1), (3, (2, 1), (1, 2), -1))),
    (1, ((0, (0, 1), (1, 0), 1), (2, (1, 2), (2, 1), 1), (3, (0, 2), (2, 0), -1))),
    (2, ((0, (0, 2), (2, 0), 1), (1, (1, 2), (2, 1), 1), (3, (1, 0), (0, 1), -1))),
)


def quaternion_from_matrix(
    r: ArrayLike, out: NDArray[np.float64] | None = None, *, signed_zero: bool = False
) -> NDArray[np.float64]:
    """Unit quaternions ``(x, y, z, w)`` from rotation matrices, shape (..., 3, 3) -> (..., 4).

    Sign convention: ``q`` and ``-q`` are the same rotation; the one with
    ``w >= 0`` is returned, and a zero component is ``+0.0``, never ``-0.0``
    (so the result, and every file written from it, is unique), unless
    ``signed_zero``: then the zeros keep the sign the arithmetic gives
    (``-0.0`` where a flipped ``+0.0``), as the session files' ``/tf`` bytes
    always had. For a
    rotation by exactly 180 degrees (``w = 0``) the sign is the one
    Shepperd's formula gives.

    Shepperd's method: per matrix, the formula built on the largest of
    (trace, m00 - m11 - m22, m11 - m00 - m22, m22 - m00 - m11) is used, so
    it never divides by a small number; each formula is evaluated only for
    the matrices that use it (a trajectory usually needs one). The result is
    normalised (a slightly non-orthogonal matrix still gives a unit
    quaternion). Vectorised over the leading axes; written into ``out``
    (shape (n, 4) for n matrices, any strides) when given. The arithmetic is
    fixed: the session writer's ``/tf`` bytes depend on it.

    Parameters
    ----------
    r : array-like, shape (..., 3, 3)
        Rotation matrices.
    out : ndarray, shape (n, 4), optional
        Destination for n = prod(r.shape[:-2]) quaternions.
    signed_zero : bool
        Keep ``-0.0`` (the session writer: its files stay byte-identical).

    Returns
    -------
    q : ndarray, shape (..., 4)
        ``out`` if given.

    Examples
    --------
    >>> quaternion_from_matrix(np.eye(3)).tolist()
    [0.0, 0.0, 0.0, 1.0]
    >>> np.round(quaternion_from_matrix(np.diag([1.0, -1.0, -1.0])), 12).tolist()
    [1.0, 0.0, 0.0, 0.0]
    """
    r = np.asarray(r, dtype=np.float64)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"expected rotation matrices of shape (..., 3, 3), got {r.shape}")
    lead = r.shape[:-2]
    r = r.reshape(-1, 3, 3)
    n = r.shape[0]
    q = np.empty((n, 4)) if out is None else out
    m00, m11, m22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    diag = np.empty((4, n))
    np.add(m00, m11, out=diag[0])
    diag[0] += m22
    np.subtract(m00, m11, out=diag[1])
    diag[1] -= m22
    np.subtract(m11, m00, out=diag[2])
    diag[2] -= m22
    np.subtract(m22, m00, out=diag[3])
    diag[3] -= m11
    k = np.argmax(diag, axis=0)
    for j, (big, others) in enumerate(_SHEPPERD):
        if n and np.all(k == j):
            idx: slice | NDArray[np.int64] = slice(None)
        elif (idx := np.flatnonzero(k == j)).size == 0:
            continue
        s = 2.0 * np.sqrt(np.maximum(diag[j][idx] + 1.0, 1e-300))
        inv = 1.0 / s
        q[idx, big] = 0.25 * s
        for c, a, b, sign in others:  # (m[a] +- m[b]) / s
            u, w = r[:, a[0], a[1]][idx], r[:, b[0], b[1]][idx]
            q[idx, c] = ((u + w) if sign > 0 else (u - w)) * inv
    norm = np.sqrt(np.einsum("ij,ij->i", q, q))
    q /= norm[:, None]
    neg = q[:, 3] < 0
    if neg.any():
        q[neg] *= -1.0
    if not signed_zero:
        q += 0.0  # -0.0 -> +0.0
    return q if out is not None else q.reshape(*lead, 4)


def matrix_from_quaternion(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrices (..., 3, 3) from quaternions ``(x, y, z, w)`` (normalised first)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
