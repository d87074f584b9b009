"""Vector helpers of the surface primitives: validation, frames, angle ranges, mesh grids."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_finite, as_points

if TYPE_CHECKING:  # pragma: no cover - typing only
    import trimesh


def _unit(v: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = as_finite(np.array(v, dtype=np.float64).reshape(-1), name)
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected shape (3,), got {np.shape(v)}")
    norm = float(np.linalg.norm(arr))
    if norm < 1e-12:
        raise ValueError(f"{name}: expected a non-zero vector, got {arr.tolist()}")
    if abs(norm - 1.0) > 1e-15:  # leave unit vectors bit-identical (idempotent)
        arr = arr / norm
    arr.setflags(write=False)
    return arr


def _vec3(v: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = as_finite(np.array(v, dtype=np.float64).reshape(-1), name)
    if arr.shape != (3,):
        raise ValueError(f"{name}: expected shape (3,), got {np.shape(v)}")
    arr.setflags(write=False)
    return arr


def _positive(x: float, name: str) -> float:
    val = float(x)
    if not (math.isfinite(val) and val > 0.0):
        raise ValueError(f"{name}: expected a finite value > 0, got {x!r}")
    return val


def _points(points: ArrayLike, name: str = "points") -> NDArray[np.float64]:
    arr = as_points(points, name)
    return arr.reshape(-1, 3) if arr.ndim == 1 else arr


def _perpendicular(n: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit vector perpendicular to unit ``n``, from the least aligned world axis."""
    k = int(np.argmin(np.abs(n)))
    e = np.zeros(3)
    e[k] = 1.0
    x = e - n[k] * n
    return x / np.linalg.norm(x)


def _frame_matrix(
    origin: NDArray[np.float64], x: NDArray[np.float64], z: NDArray[np.float64]
) -> NDArray[np.float64]:
    y = np.array(
        [
            z[1] * x[2] - z[2] * x[1],
            z[2] * x[0] - z[0] * x[2],
            z[0] * x[1] - z[1] * x[0],
        ]
    )
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, y, z, origin
    return out


def _safe_normalize(v: NDArray[np.float64]) -> NDArray[np.float64]:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = v / norm
    return np.where(norm > 0.0, out, np.nan)


def _unit_directions(directions: ArrayLike) -> NDArray[np.float64]:
    d = _points(directions, "directions")
    norm = np.linalg.norm(d, axis=-1, keepdims=True)
    if np.any(norm <= 0.0):
        raise ValueError("directions: expected non-zero vectors")
    return d / norm


def _first_root(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Smallest root t >= 0 of ``a t² + 2 b t + c = 0`` (a > 0), NaN if none."""
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = b * b - a * c
        sq = np.sqrt(np.where(disc >= 0.0, disc, np.nan))
        t1 = (-b - sq) / a
        t2 = (-b + sq) / a
    t = np.where(t1 >= 0.0, t1, np.where(t2 >= 0.0, t2, np.nan))
    return np.where(a > 0.0, t, np.nan)


def _angle_range(angles: NDArray[np.float64]) -> tuple[float, float]:
    """Start and width [rad] of the smallest arc that holds all ``angles``."""
    a = np.sort(np.mod(angles, 2.0 * np.pi))
    gaps = np.diff(np.concatenate([a, [a[0] + 2.0 * np.pi]]))
    k = int(np.argmax(gaps))
    start = a[(k + 1) % a.size]
    width = 2.0 * np.pi - float(gaps[k])
    return float(start), width


def _grid_faces(rows: int, cols: int) -> NDArray[np.int64]:
    """Two triangles per cell of a ``rows x cols`` vertex grid (row-major)."""
    r, c = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    v00 = (r * cols + c).ravel()
    v01, v10 = v00 + 1, v00 + cols
    v11 = v10 + 1
    return np.concatenate(
        [np.stack([v00, v10, v11], axis=1), np.stack([v00, v11, v01], axis=1)]
    )


def _trimesh(
    vertices: NDArray[np.float64], faces: NDArray[np.int64]
) -> trimesh.Trimesh:
    import trimesh  # lazy: heavy import

    return trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
