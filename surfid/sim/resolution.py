"""The resolution simulated logs are written with (quantised joints and wrench).

A lab log stores joints in the motors' encoder steps and the wrench in the
sensor's counts; :class:`LogResolution` and the quantisers of this module
round the simulated values the same way (used by
:func:`surfid.sim.simulate.simulate_probing`, importable from there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from surfid.robot.model import RobotModel


@dataclass(frozen=True, slots=True, kw_only=True)
class LogResolution:
    """Resolution of the logged values, in the lab files' units.

    The lab's loggers print a fixed number of decimals (``lab-logs.md``:
    ``141.3717`` motor rad, ``-0.012`` N); the simulator rounds what it logs
    to the same steps, so written files look like (and are as large as) the
    lab's. The rounded values are chosen so that the writers' conversions
    (motor radians, raw axes, N·dm) give back exactly the rounded decimals.
    The controller and the truth use the unrounded values.

    Attributes
    ----------
    time : float
        [s].
    motor : float
        Joint positions and references [motor rad].
    motor_velocity : float
        [motor rad/s].
    torque : float
        Motor torques [N·m].
    force : float
        Raw forces [N].
    moment : float
        Raw moments [raw torque unit, N·dm for the JR3].
    """

    time: float = 1e-6
    motor: float = 1e-4
    motor_velocity: float = 1e-4
    torque: float = 1e-4
    force: float = 1e-3
    moment: float = 1e-3

    def to_dict(self) -> dict[str, float]:
        """JSON-ready."""
        return {name: getattr(self, name) for name in self.__slots__}


def _decimals(step: float) -> int:
    return max(0, int(round(-math.log10(step))))


def _snap(target: NDArray, forward, guess: NDArray, slope: NDArray) -> NDArray:
    """SI values ``x`` near ``guess`` with ``forward(x) == target`` exactly.

    ``slope`` (k,) is d forward_j / d x_j (``forward`` is nearly diagonal).
    A few Newton steps on all columns, then one-ulp nudges; values that
    cannot be matched exactly keep the nearest found (a few more digits in the
    file, nothing else).
    """
    x = guess.copy()
    for it in range(10):
        out = forward(x)
        bad = out != target
        if not bad.any():
            break
        rows, cols = np.nonzero(bad)
        if it < 5:
            x[rows, cols] += (target[rows, cols] - out[rows, cols]) / slope[cols]
        else:
            up = (out[rows, cols] < target[rows, cols]) == (slope[cols] > 0)
            x[rows, cols] = np.where(up, np.nextafter(x[rows, cols], np.inf),
                                     np.nextafter(x[rows, cols], -np.inf))
    return x


def quantize_joints(robot: RobotModel, q: NDArray, step: float) -> NDArray:
    """Joint values [rad] whose motor angles are exact multiples of ``step``."""
    from surfid.robot import joints_from_motors, motors_from_joints

    d = _decimals(step)
    target = np.round(motors_from_joints(robot, q), d)

    def fwd(x):
        return motors_from_joints(robot, x)

    return _snap(target, fwd, joints_from_motors(robot, target),
                 np.diag(robot.drive.motor_from_joint))


def quantize_wrench(robot: RobotModel, wrench: NDArray, force_step: float,
                    moment_step: float) -> NDArray:
    """Wrench in S [N, N·m] whose raw values are exact multiples of the steps."""
    signs = robot.sensor.raw_signs
    raw = wrench / signs
    target = np.concatenate([np.round(raw[:, :3], _decimals(force_step)),
                             np.round(raw[:, 3:], _decimals(moment_step))], axis=1) + 0.0
    return _snap(target, lambda v: v / signs, target * signs, 1.0 / signs)


def _quantize_log(robot: RobotModel, res: LogResolution, t, q, q_ref, qd, tau, wrench):
    t = np.round(t, _decimals(res.time))
    q = quantize_joints(robot, q, res.motor)
    q_ref = quantize_joints(robot, q_ref, res.motor)
    qd = quantize_joints(robot, qd, res.motor_velocity)
    tau = np.round(tau, _decimals(res.torque)) + 0.0
    wrench = quantize_wrench(robot, wrench, res.force, res.moment)
    return t, q, q_ref, qd, tau, wrench
