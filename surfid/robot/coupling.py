"""Motor radians <-> joint angles, with the wrist coupling.

The lab's robot system logs joints in motor radians. With gear ratios ``N``
and the coupling matrix ``C`` of the robot file,
``q = diag(1/N) @ C @ m``; on the IRB-2000 ``q_i = m_i / N_i`` for joints
1..5 and ``q6 = (m6 + m5) / N6`` (thesis, section 5.2). Velocities convert
with the same linear map.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_joints
from surfid.robot.model import RobotModel


def joints_from_motors(robot: RobotModel, motors: ArrayLike) -> NDArray[np.float64]:
    """Joint angles (or velocities) from motor angles (or velocities).

    Parameters
    ----------
    robot : RobotModel
    motors : array-like, shape (..., 6)
        Motor angles [motor rad] or velocities [motor rad/s].

    Returns
    -------
    q : ndarray, shape (..., 6)
        Joint angles [rad] or velocities [rad/s].

    Examples
    --------
    The lab's example row (``lab-logs.md``) is the thesis start pose:

    >>> from surfid.robot import load_robot
    >>> robot = load_robot("irb2000")
    >>> q = joints_from_motors(robot, [0, 0, 0, 141.3717, 125.6637, -125.6637])
    >>> np.round(np.degrees(q), 3).tolist()
    [0.0, 0.0, 0.0, 90.0, 90.0, 0.0]
    """
    m = as_joints(motors, "motors")
    return _apply(robot.drive.joint_from_motor, m)


def motors_from_joints(robot: RobotModel, joints: ArrayLike) -> NDArray[np.float64]:
    """Motor angles (or velocities) from joint angles (or velocities).

    Parameters
    ----------
    robot : RobotModel
    joints : array-like, shape (..., 6)
        Joint angles [rad] or velocities [rad/s].

    Returns
    -------
    motors : ndarray, shape (..., 6)
        Motor angles [motor rad] or velocities [motor rad/s].
    """
    q = as_joints(joints, "joints")
    return _apply(robot.drive.motor_from_joint, q)


def _apply(matrix: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x @ matrix.T`` term by term over the non-zero entries.

    The coupling matrices are sparse (diagonal plus the wrist term); a BLAS
    matmul on (n, 6) arrays is slower and multi-threaded for nothing.
    """
    out = np.zeros(x.shape)
    for i in range(6):
        for j in np.flatnonzero(matrix[i]):
            out[..., i] += matrix[i, j] * x[..., j]
    return out
