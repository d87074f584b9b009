"""What a simulated session really was: the truth next to the log.

:class:`SimTruth` holds the true contact points, normals, forces and
compressions per log sample, the contact intervals, the scene, payload and
noise; :class:`SimResult` bundles it with the log and the 1 kHz force signal
and writes ``LOG.truth.json``. Importable from :mod:`surfid.sim.simulate`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from surfid.io.records import ProbeLog
from surfid.robot.model import Payload
from surfid.sim.controller import LimitEvent
from surfid.sim.scene import Scene
from surfid.sim.sensor import SensorNoise

STARTED = "2000-10-03T10:15:00"
"""Start time written into simulated logs (fixed: logs must be reproducible)."""

TRUTH_FORMAT = "surfid-sim-truth"
TRUTH_VERSION = 1


@dataclass(frozen=True, slots=True, kw_only=True)
class ContactInterval:
    """A stretch of time with the ball touching the scene.

    Attributes
    ----------
    t_start, t_stop : float
        First and last sensor sample in contact [s].
    surfaces : tuple of int
        Indices of the surfaces touched during the interval.
    """

    t_start: float
    t_stop: float
    surfaces: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"t_start": self.t_start, "t_stop": self.t_stop, "surfaces": list(self.surfaces)}


def _ro(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, slots=True, kw_only=True)
class SimTruth:
    """Ground truth of a simulated session, per log sample (n) and overall.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Log time stamps [s].
    in_contact : ndarray of bool, shape (n,)
    surface : ndarray of int, shape (n,)
        Index of the surface with the largest normal force (-1: none).
    point : ndarray, shape (n, 3)
        Closest point of the true surface to the ball centre [m], base (NaN
        out of contact). With several contacts: the one of ``surface``.
    normal : ndarray, shape (n, 3)
        Outward unit normal there (NaN out of contact).
    normal_force : ndarray, shape (n,)
        Fn of that contact [N].
    friction_force : ndarray, shape (n, 3)
        Friction force on the ball, base [N].
    n_contacts : ndarray of int, shape (n,)
    compression : ndarray, shape (n,)
        Spring compression [m].
    tip : ndarray, shape (n, 3)
        Tip-ball centre [m], base (the TCP at that compression).
    wrench_true : ndarray, shape (n, 6)
        Noise- and drift-free reading in S [N, N·m] (contact + gravity - reset).
    contact_wrench : ndarray, shape (n, 6)
        Contact wrench alone in S, moment about S's origin [N, N·m].
    bias : ndarray, shape (n, 6)
        The drift component of the reading [N, N·m].
    intervals : tuple of ContactInterval
        From the sensor-rate samples.
    events : tuple of LimitEvent
        Samples whose references were held (limits, speed, IK) or waits that
        timed out.
    scene : Scene
    payload : Payload
        The true payload.
    noise : SensorNoise
    seed : int or None
    info : Mapping[str, Any]
        Robot, controller, physics and trajectory parameters.
    """

    t: NDArray[np.float64]
    in_contact: NDArray[np.bool_]
    surface: NDArray[np.int64]
    point: NDArray[np.float64]
    normal: NDArray[np.float64]
    normal_force: NDArray[np.float64]
    friction_force: NDArray[np.float64]
    n_contacts: NDArray[np.int64]
    compression: NDArray[np.float64]
    tip: NDArray[np.float64]
    wrench_true: NDArray[np.float64]
    contact_wrench: NDArray[np.float64]
    bias: NDArray[np.float64]
    intervals: tuple[ContactInterval, ...]
    events: tuple[LimitEvent, ...]
    scene: Scene
    payload: Payload
    noise: SensorNoise
    seed: int | None
    info: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("t", "in_contact", "surface", "point", "normal", "normal_force",
                     "friction_force", "n_contacts", "compression", "tip", "wrench_true",
                     "contact_wrench", "bias"):
            object.__setattr__(self, name, _ro(getattr(self, name)))
        object.__setattr__(self, "info", MappingProxyType(dict(self.info)))

    def to_dict(self, every: int = 1) -> dict[str, Any]:
        """JSON-ready truth (format in ``docs/simulator.md``).

        Per-sample values are listed for the samples in contact only (their
        indices into the log are in ``samples.index``), rounded to 0.1 µm
        (points, compression), 1e-9 (normals) and 1 µN (forces).

        Parameters
        ----------
        every : int
            List only every ``every``-th contact sample (1: all).
        """
        if not (isinstance(every, int) and every >= 1):
            raise ValueError(f"every: expected a positive integer, got {every!r}")
        idx = np.flatnonzero(self.in_contact)[::every]
        pl = self.payload
        return {
            "format": TRUTH_FORMAT,
            "version": TRUTH_VERSION,
            "seed": self.seed,
            "units": "SI (m, rad, s, N, N*m); points and normals in the base frame",
            "n_samples": int(self.t.size),
            "h": self.info.get("h"),
            "scene": self.scene.to_dict(),
            "payload": {"mass": pl.mass, "cog": pl.cog.tolist(), "gravity": pl.gravity},
            "noise": self.noise.to_dict(),
            "info": _jsonable(dict(self.info)),
            "intervals": [iv.to_dict() for iv in self.intervals],
            "events": [e.to_dict() for e in self.events],
            "samples": {
                "every": every,
                "index": idx.tolist(),
                "t": np.round(self.t[idx], 6).tolist(),
                "surface": self.surface[idx].tolist(),
                "n_contacts": self.n_contacts[idx].tolist(),
                "point": np.round(self.point[idx], 7).tolist(),
                "normal": np.round(self.normal[idx], 9).tolist(),
                "normal_force": np.round(self.normal_force[idx], 6).tolist(),
                "friction_force": np.round(self.friction_force[idx], 6).tolist(),
                "compression": np.round(self.compression[idx], 7).tolist(),
            },
        }


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    return x


def write_json_atomic(data: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Write ``data`` as compact JSON via a temporary file and :func:`os.replace`."""
    from surfid._files import atomic_write_text

    text = json.dumps(data, separators=(",", ":"), allow_nan=False) + "\n"
    atomic_write_text(path, text)


@dataclass(frozen=True, slots=True, kw_only=True)
class SimResult:
    """What a simulation produces.

    Attributes
    ----------
    log : ProbeLog
        The session as a reader would return it (controller rate).
    force_t : ndarray, shape (m,)
        Sensor-rate time stamps [s] (1 kHz by default).
    force_wrench : ndarray, shape (m, 6)
        Sensor-rate readings in S [N, N·m], zeroed at the reset pose (the
        controller-rate ``log.wrench`` is every k-th of them).
    truth : SimTruth
    """

    log: ProbeLog
    force_t: NDArray[np.float64]
    force_wrench: NDArray[np.float64]
    truth: SimTruth

    def write_truth(self, path: str | os.PathLike[str], *, every: int = 1) -> None:
        """Write the truth as JSON (atomically; format in ``docs/simulator.md``).

        Parameters
        ----------
        path : path-like
        every : int
            Keep every ``every``-th contact sample in ``samples`` (1: all).
        """
        write_json_atomic(self.truth.to_dict(every), path)
