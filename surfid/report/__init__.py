"""Outputs of ``surfid fit``: report.json, report.html, meshes and scene.mcap.

- :mod:`surfid.report.schema`: the versioned JSON Schema of ``report.json``
  and the per-surface entries (``docs/report.md``);
- :mod:`surfid.report.html`: the self-contained ``report.html``;
- :mod:`surfid.report.mesh`: ``surfaces.glb`` / ``.ply`` / ``.stl``,
  ``contacts.ply`` and ``contacts_mesh.ply``;
- :mod:`surfid.report.scene_mcap`: ``scene.mcap`` for Foxglove / RViz.

Every writer takes the JSON report (a dict) and a :class:`FitData` holding the
arrays behind it. All arrays are SI in the robot base frame. Heavy libraries
(matplotlib, trimesh, open3d, mcap) are imported inside the writers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FitData"]


def _ro(x, dtype=np.float64, shape_tail: tuple[int, ...] = ()) -> NDArray:
    arr = np.array(x, dtype=dtype)
    if shape_tail and arr.shape[arr.ndim - len(shape_tail):] != shape_tail:
        raise ValueError(f"expected shape (n, {', '.join(map(str, shape_tail))}), got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class FitData:
    """The arrays behind a report, for the writers (SI, robot base frame).

    Samples of all runs of the input are concatenated (``run`` tells them
    apart); contact points are the samples used for geometry.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time [s] of every sample.
    run : ndarray of int, shape (n,)
        Run index of every sample.
    q : ndarray, shape (n, 6)
        Joint angles [rad] (NaN rows where invalid).
    normal_force : ndarray, shape (n,)
        Filtered contact normal force ``-Fz`` [N] (NaN where invalid).
    raw_normal_force : ndarray, shape (n,)
        Unfiltered gravity-compensated ``-Fz`` [N].
    used : ndarray of bool, shape (n,)
        Samples kept for geometry.
    tcp_base : ndarray, shape (n, 3)
        Tip-ball centre [m] (NaN where invalid).
    points_base : ndarray, shape (m, 3)
        Contact points [m].
    normals_base : ndarray, shape (m, 3)
        Measured outward unit normals.
    point_time : ndarray, shape (m,)
        Time [s] of each contact point.
    point_run : ndarray of int, shape (m,)
    force_base : ndarray, shape (m, 3)
        Contact force on the tool, base axes [N] (for arrows).
    weights : ndarray, shape (m,)
    fits : tuple of surfid.fit.SurfaceFit
        Inlier masks index ``points_base``.
    stderr_inflation : tuple of float
        Factor applied to each fit's covariance for correlated residuals
        (:func:`surfid.fit.probing.autocorrelation_time`); 1 if not applied.
    segments : tuple of (float, float, int)
        ``(t_start, t_end, run)`` of each contact [s].
    thresholds : mapping
        Contact thresholds [N] (``enter_force_N``, ``exit_force_N``).
    robot : surfid.robot.RobotModel or None
    """

    t: NDArray[np.float64]
    run: NDArray[np.int64]
    q: NDArray[np.float64]
    normal_force: NDArray[np.float64]
    raw_normal_force: NDArray[np.float64]
    used: NDArray[np.bool_]
    tcp_base: NDArray[np.float64]
    points_base: NDArray[np.float64]
    normals_base: NDArray[np.float64]
    point_time: NDArray[np.float64]
    point_run: NDArray[np.int64]
    force_base: NDArray[np.float64]
    weights: NDArray[np.float64]
    fits: tuple[Any, ...] = ()
    stderr_inflation: tuple[float, ...] = ()
    segments: tuple[tuple[float, float, int], ...] = ()
    thresholds: Mapping[str, Any] = field(default_factory=dict)
    robot: Any = None

    def __post_init__(self) -> None:
        t = _ro(self.t)
        n = t.shape[0]
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "run", _ro(self.run, np.int64))
        object.__setattr__(self, "q", _ro(self.q, shape_tail=(6,)))
        object.__setattr__(self, "normal_force", _ro(self.normal_force))
        object.__setattr__(self, "raw_normal_force", _ro(self.raw_normal_force))
        object.__setattr__(self, "used", _ro(self.used, bool))
        object.__setattr__(self, "tcp_base", _ro(self.tcp_base, shape_tail=(3,)))
        for name in ("run", "q", "normal_force", "raw_normal_force", "used", "tcp_base"):
            if getattr(self, name).shape[0] != n:
                raise ValueError(f"{name}: expected {n} rows, got {getattr(self, name).shape[0]}")
        p = _ro(self.points_base, shape_tail=(3,)).reshape(-1, 3)
        m = p.shape[0]
        object.__setattr__(self, "points_base", p)
        object.__setattr__(self, "normals_base", _ro(self.normals_base).reshape(-1, 3))
        object.__setattr__(self, "point_time", _ro(self.point_time).reshape(-1))
        object.__setattr__(self, "point_run", _ro(self.point_run, np.int64).reshape(-1))
        object.__setattr__(self, "force_base", _ro(self.force_base).reshape(-1, 3))
        object.__setattr__(self, "weights", _ro(self.weights).reshape(-1))
        for name in ("normals_base", "point_time", "point_run", "force_base", "weights"):
            if getattr(self, name).shape[0] != m:
                raise ValueError(f"{name}: expected {m} rows, got {getattr(self, name).shape[0]}")
        object.__setattr__(self, "fits", tuple(self.fits))
        infl = tuple(float(x) for x in self.stderr_inflation) or (1.0,) * len(self.fits)
        if len(infl) != len(self.fits):
            raise ValueError(f"stderr_inflation: expected {len(self.fits)} values, got {len(infl)}")
        object.__setattr__(self, "stderr_inflation", infl)
        object.__setattr__(self, "segments", tuple(tuple(s) for s in self.segments))
        object.__setattr__(self, "thresholds", MappingProxyType(dict(self.thresholds)))

    @property
    def labels(self) -> NDArray[np.int64]:
        """Surface index of every contact point (-1: not an inlier of any)."""
        lab = np.full(self.points_base.shape[0], -1, dtype=np.int64)
        for i, f in enumerate(self.fits):
            lab[np.asarray(f.inliers, bool)] = i
        return lab

    def inlier_points(self, i: int) -> NDArray[np.float64]:
        """Inlier points (k, 3) [m] of surface ``i``."""
        return self.points_base[np.asarray(self.fits[i].inliers, bool)]
