"""The poses of a probing run, computed once: the first stage record.

:class:`RunPoses` holds, for every sample of a run, the transform of the
sensor frame S to the base frame and what the later stages take from it (the
unloaded tip-ball centre and the tool axis). The wrench stage takes the
sensor rotations for gravity compensation, the free-air test and the contact
geometry the ball centres and the tool axis, the offset model of the fit the
rotations at the contact points: forward kinematics runs once per run
(``docs/architecture.md``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._records import frozen
from surfid.robot.kinematics import forward_kinematics, tcp2sensor
from surfid.robot.model import RobotModel

__all__ = ["RunPoses"]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RunPoses:
    """Sensor, tip-ball and tool-axis poses of every sample of a run (base frame).

    Samples that are not valid get the pose at q = 0 (a finite placeholder:
    every later stage masks them out).

    Attributes
    ----------
    valid : ndarray of bool, shape (n,)
        Samples whose joints were used.
    sensor2base : ndarray, shape (n, 4, 4)
        Transform from the sensor frame S to the base frame [m].
    tcp_unloaded : ndarray, shape (n, 3)
        Centre of the tip ball with the spring unloaded, in base [m].
    push : ndarray, shape (n, 3)
        Displacement of the ball centre per metre of spring compression, in
        base (unit vector towards the flange).
    tool_axis : ndarray, shape (n, 3)
        Outward tool axis ``-z_S`` in base (unit vectors).
    """

    valid: NDArray[np.bool_]
    sensor2base: NDArray[np.float64]
    tcp_unloaded: NDArray[np.float64]
    push: NDArray[np.float64]
    tool_axis: NDArray[np.float64]

    def __post_init__(self) -> None:
        n = self.valid.shape[0]
        if self.sensor2base.shape != (n, 4, 4):
            raise ValueError(f"sensor2base: expected shape ({n}, 4, 4), "
                             f"got {self.sensor2base.shape}")
        for name in ("tcp_unloaded", "push", "tool_axis"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(f"{name}: expected shape ({n}, 3), "
                                 f"got {getattr(self, name).shape}")

    @classmethod
    def from_joints(cls, robot: RobotModel, q: ArrayLike,
                    valid: ArrayLike | None = None) -> RunPoses:
        """Forward kinematics of joint angles q (n, 6) [rad], once.

        ``valid`` (n,) bool, default all: rows that are not valid are
        evaluated at q = 0.
        """
        q = np.asarray(q, dtype=np.float64)
        ok = np.ones(q.shape[0], bool) if valid is None else np.asarray(valid, bool)
        s2b = forward_kinematics(robot, np.where(ok[:, None], q, 0.0), "sensor")
        rot = s2b[:, :3, :3]
        free_s = tcp2sensor(robot, 0.0)[:3, 3]
        push_s = free_s - tcp2sensor(robot, 1.0)[:3, 3]
        return cls(valid=frozen(ok, bool), sensor2base=frozen(s2b),
                   tcp_unloaded=frozen(s2b[:, :3, 3] + rot @ free_s),
                   push=frozen(rot @ push_s), tool_axis=frozen(-rot[:, :, 2]))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.valid.shape[0])

    @property
    def rotations(self) -> NDArray[np.float64]:
        """Sensor-to-base rotations, shape (n, 3, 3)."""
        return self.sensor2base[:, :3, :3]

    def flange2base(self, robot: RobotModel) -> NDArray[np.float64]:
        """Flange-to-base transforms (n, 4, 4) [m], from the sensor poses."""
        return self.sensor2base @ np.linalg.inv(robot.sensor.sensor2flange())

    def take(self, index: ArrayLike) -> RunPoses:
        """The poses of the samples ``index`` (bool mask or integer indices)."""
        return RunPoses(valid=self.valid[index], sensor2base=self.sensor2base[index],
                        tcp_unloaded=self.tcp_unloaded[index], push=self.push[index],
                        tool_axis=self.tool_axis[index])
