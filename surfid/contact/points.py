"""The contact stage's records: a run's contacts and the contact points of all runs.

:class:`RunContact` is what the contact stage found in one run (the
segmentation, the per-sample geometry, its points); :class:`ContactPoints`
are the weighted contact points handed to the fit, with what the fit's
sensor-offset model needs at each point. All positions in the base frame.
See ``docs/contact.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.contact.geometry import ContactGeometry
from surfid.contact.segment import ContactSegmentation

__all__ = ["ContactPoints", "RunContact"]

_FIELDS = ("points", "normals", "weights", "time", "run", "force", "rotations",
           "use_force", "offset_terms")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ContactPoints:
    """Weighted contact points, in time order run by run.

    Attributes
    ----------
    points : ndarray, shape (m, 3)
        Contact points [m], base frame.
    normals : ndarray, shape (m, 3)
        Outward unit normals, base frame.
    weights : ndarray, shape (m,)
        Fit weights (> 0).
    time : ndarray, shape (m,)
        Sample times [s].
    run : ndarray of int, shape (m,)
        Run index of each point.
    force : ndarray, shape (m, 3)
        Filtered contact force [N], base axes.
    rotations : ndarray, shape (m, 3, 3)
        Sensor-to-base rotations at the points.
    use_force : ndarray of bool, shape (m,)
        The normal is the force direction (else the tool axis).
    offset_terms : ndarray, shape (m, k)
        The sensor offset's error model at the points
        (:func:`surfid.wrench.offset_error.offset_factors`).
    """

    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    weights: NDArray[np.float64]
    time: NDArray[np.float64]
    run: NDArray[np.int64]
    force: NDArray[np.float64]
    rotations: NDArray[np.float64]
    use_force: NDArray[np.bool_]
    offset_terms: NDArray[np.float64]

    def __post_init__(self) -> None:
        m = self.points.shape[0]
        for name in _FIELDS:
            if getattr(self, name).shape[0] != m:
                raise ValueError(f"{name}: expected {m} rows, got {getattr(self, name).shape[0]}")

    @property
    def n(self) -> int:
        """Number of points."""
        return int(self.points.shape[0])

    @classmethod
    def from_geometry(cls, geo: ContactGeometry, t: ArrayLike, run: int,
                      rotations: ArrayLike, offset_terms: ArrayLike) -> ContactPoints:
        """The weighted samples (``geo.weights > 0``) of one run.

        ``t`` (n,) [s] are the run's sample times; ``rotations`` (k, 3, 3)
        and ``offset_terms`` (k, c) are given at the k weighted samples.
        """
        keep = geo.weights > 0
        k = int(np.count_nonzero(keep))
        return cls(points=geo.points_base[keep], normals=geo.normals_base[keep],
                   weights=geo.weights[keep], time=np.asarray(t, float)[keep],
                   run=np.full(k, int(run)), force=geo.force_base[keep],
                   rotations=np.asarray(rotations, float).reshape(k, 3, 3),
                   use_force=geo.use_force[keep], offset_terms=np.asarray(offset_terms, float))

    @classmethod
    def concat(cls, parts: Sequence[ContactPoints]) -> ContactPoints:
        """The points of ``parts`` one after the other (an empty set if none)."""
        if not parts:
            return cls(points=np.zeros((0, 3)), normals=np.zeros((0, 3)), weights=np.zeros(0),
                       time=np.zeros(0), run=np.zeros(0, int), force=np.zeros((0, 3)),
                       rotations=np.zeros((0, 3, 3)), use_force=np.zeros(0, bool),
                       offset_terms=np.zeros((0, 5)))
        return cls(**{name: np.concatenate([getattr(p, name) for p in parts])
                      for name in _FIELDS})

    def take(self, index: ArrayLike) -> ContactPoints:
        """The points ``index`` (integer indices or a boolean mask)."""
        return ContactPoints(**{name: getattr(self, name)[index] for name in _FIELDS})

    def thin(self, max_points: int) -> tuple[ContactPoints, NDArray[np.intp]]:
        """At most ``max_points`` points taken evenly, and their indices."""
        idx = np.arange(self.n)
        if self.n > max_points:
            idx = np.unique(np.linspace(0, self.n - 1, max_points).round().astype(int))
            return self.take(idx), idx
        return self, idx


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RunContact:
    """The contacts of one run.

    Attributes
    ----------
    run : int
        Run index.
    segmentation : ContactSegmentation
        The contacts found (hysteresis, trimming).
    geometry : ContactGeometry
        Per-sample ball centres, points, normals and weights (base frame).
    points : ContactPoints
        The run's weighted contact points.
    """

    run: int
    segmentation: ContactSegmentation
    geometry: ContactGeometry
    points: ContactPoints


