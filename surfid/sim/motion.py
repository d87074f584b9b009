"""The feed-forward trajectory record of the simulated force controller.

:class:`Trajectory` holds one entry per controller sample (the tool pose and the
force-control and wait-for-contact flags :class:`surfid.sim.controller.ForceController`
reads); the patterns of :mod:`surfid.sim.patterns` and the waypoints of
:mod:`surfid.sim.waypoints` build it. All are importable from :mod:`surfid.sim.trajectory`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from surfid.errors import SurfidError
from surfid.robot.model import RobotModel

THESIS_START = (0.0, 0.0, 0.0, math.pi / 2, math.pi / 2, 0.0)
"""The thesis' start pose q = (0, 0, 0, 90°, 90°, 0) [rad]."""


class TrajectoryFileError(SurfidError, ValueError):
    """A waypoint file is invalid; the message names the file and line."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Trajectory:
    """Feed-forward for the controller, one entry per controller sample.

    Attributes
    ----------
    name : str
    h : float
        Sample time [s].
    tcp2base : ndarray, shape (m, 4, 4)
        Nominal pose of the unloaded TCP [m]; only its increments are used
        after the first sample (they are overlaid on the controller's pose).
    force_control : ndarray of bool, shape (m,)
        Force control (and reorientation) active at this sample; off, the PI
        state is frozen (lift-off and transfers of a raster).
    wait : ndarray of bool, shape (m,)
        The trajectory stops at this sample until contact is established
        (the filtered -Fz exceeds ``ControllerParams.contact_force``).
    joints : ndarray, shape (m, 6) or None
        Joint values [rad] of a joint-space trajectory. Until force control
        first engages they are sent directly (no IK), so singular poses such
        as q5 = 0 are fine in pure position control.
    q_start : ndarray, shape (6,)
        Joints at t = 0 [rad].
    overlay : {"base", "tool"}
        ``"base"``: increments are applied in base axes (the thesis' circle).
        ``"tool"``: they are turned by the smallest rotation taking the
        trajectory's tool axis to the commanded one (the reorientation), so a
        raster follows the surface's estimated tangent plane and lifts off
        along the current tool axis.
    approach_speed : float
        While waiting for contact, advance along the tool axis at this speed
        [m/s] (a guarded move) instead of letting the force PI search (the
        thesis' way: about 4 mm/s with K = -1 mm/N, Ti = 0.5 s). 0: PI search.
    meta : Mapping[str, Any]
        Description for the truth file.
    """

    name: str
    h: float
    tcp2base: NDArray[np.float64]
    force_control: NDArray[np.bool_]
    wait: NDArray[np.bool_]
    q_start: NDArray[np.float64]
    joints: NDArray[np.float64] | None = None
    overlay: Literal["base", "tool"] = "base"
    approach_speed: float = 0.0
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.approach_speed) and self.approach_speed >= 0):
            raise ValueError(f"approach_speed: expected a non-negative number [m/s], "
                             f"got {self.approach_speed!r}")
        t = np.array(self.tcp2base, dtype=np.float64)
        if t.ndim != 3 or t.shape[1:] != (4, 4) or t.shape[0] < 1:
            raise ValueError(f"tcp2base: expected shape (m, 4, 4), got {t.shape}")
        m = t.shape[0]
        t.setflags(write=False)
        object.__setattr__(self, "tcp2base", t)
        for name in ("force_control", "wait"):
            a = np.array(getattr(self, name), dtype=bool).reshape(-1)
            if a.shape != (m,):
                raise ValueError(f"{name}: expected shape ({m},), got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        q0 = np.array(self.q_start, dtype=np.float64).reshape(-1)
        if q0.shape != (6,):
            raise ValueError(f"q_start: expected shape (6,), got {q0.shape}")
        q0.setflags(write=False)
        object.__setattr__(self, "q_start", q0)
        if self.joints is not None:
            j = np.array(self.joints, dtype=np.float64)
            if j.shape != (m, 6):
                raise ValueError(f"joints: expected shape ({m}, 6), got {j.shape}")
            j.setflags(write=False)
            object.__setattr__(self, "joints", j)
        if self.overlay not in ("base", "tool"):
            raise ValueError(f"overlay: expected 'base' or 'tool', got {self.overlay!r}")
        object.__setattr__(self, "meta", MappingProxyType(dict(self.meta)))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.tcp2base.shape[0])

    @property
    def duration(self) -> float:
        """Nominal duration [s] (without waiting for contact)."""
        return (self.n - 1) * self.h


def _start_pose(robot: RobotModel, q_start) -> NDArray[np.float64]:
    from surfid.robot import forward_kinematics

    return forward_kinematics(robot, np.asarray(q_start, dtype=np.float64), "tcp")


def _poses(rot: NDArray[np.float64], pos: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.zeros((pos.shape[0], 4, 4))
    out[:, :3, :3] = rot
    out[:, :3, 3] = pos
    out[:, 3, 3] = 1.0
    return out


def _smooth(n: int) -> NDArray[np.float64]:
    """Cosine blend from 0 to 1 over n steps (n >= 1), excluding 0, including 1."""
    s = np.arange(1, n + 1) / n
    return 0.5 - 0.5 * np.cos(np.pi * s)
