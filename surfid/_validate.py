"""Input coercion at the public boundary.

Each ``as_*`` returns a C-contiguous float64 array of the documented shape or
raises ``ValueError`` naming the parameter and the shape received. Internal
helpers trust their inputs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def _as_trailing(x: ArrayLike, tail: tuple[int, ...], name: str) -> NDArray[np.float64]:
    arr = np.ascontiguousarray(x, dtype=np.float64)
    if arr.ndim < len(tail) or arr.shape[arr.ndim - len(tail) :] != tail:
        want = ", ".join(["..."] + [str(t) for t in tail])
        raise ValueError(f"{name}: expected shape ({want}), got {arr.shape}")
    return arr


def as_joints(q: ArrayLike, name: str = "q") -> NDArray[np.float64]:
    """Joint or motor values, shape (..., 6)."""
    return _as_trailing(q, (6,), name)


def as_wrench(w: ArrayLike, name: str = "wrench") -> NDArray[np.float64]:
    """Wrenches [Fx, Fy, Fz, Mx, My, Mz], shape (..., 6)."""
    return _as_trailing(w, (6,), name)


def as_points(p: ArrayLike, name: str = "points") -> NDArray[np.float64]:
    """Points or vectors, shape (..., 3)."""
    return _as_trailing(p, (3,), name)


def as_transforms(t: ArrayLike, name: str = "transform") -> NDArray[np.float64]:
    """Homogeneous transforms, shape (..., 4, 4)."""
    return _as_trailing(t, (4, 4), name)


def as_finite(x: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    """Raise ``ValueError`` if ``x`` holds NaN or Inf."""
    if not np.all(np.isfinite(x)):
        bad = int(np.count_nonzero(~np.isfinite(x)))
        raise ValueError(f"{name}: expected finite values, found {bad} NaN/Inf")
    return x
