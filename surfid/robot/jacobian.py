"""Wrench transforms (thesis eq. 4) and the geometric Jacobian.

Wrenches are ordered ``[Fx, Fy, Fz, Mx, My, Mz]`` (force first) and twists
``[vx, vy, vz, wx, wy, wz]``. A wrench "in frame A" is expressed in A's axes
with the moment taken about A's origin.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_joints, as_transforms, as_wrench
from surfid.robot.kinematics import Frame, _chain, frame2flange
from surfid.robot.model import RobotModel


def skew(p: ArrayLike) -> NDArray[np.float64]:
    """Cross-product matrix ``[p]x`` (thesis: the operator P×), shape (..., 3, 3)."""
    p = np.asarray(p, dtype=np.float64)
    out = np.zeros((*p.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -p[..., 2], p[..., 1]
    out[..., 1, 0], out[..., 1, 2] = p[..., 2], -p[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -p[..., 1], p[..., 0]
    return out


def wrench_transform_matrix(a2b: ArrayLike) -> NDArray[np.float64]:
    """Matrix mapping a wrench in frame A to the same wrench in frame B.

    .. math::

        \\begin{pmatrix} F_B \\\\ M_B \\end{pmatrix} =
        \\begin{pmatrix} R & 0 \\\\ [p]_\\times R & R \\end{pmatrix}
        \\begin{pmatrix} F_A \\\\ M_A \\end{pmatrix}

    where ``a2b = (R, p)`` is the pose of A in B. This is the thesis' force
    Jacobian (eq. 4) with A = S and B = base, and the transpose of the
    adjoint of ``b2a``.

    Parameters
    ----------
    a2b : array-like, shape (..., 4, 4)

    Returns
    -------
    ndarray, shape (..., 6, 6)
    """
    t = as_transforms(a2b, "a2b")
    r = t[..., :3, :3]
    out = np.zeros((*t.shape[:-2], 6, 6))
    out[..., :3, :3] = r
    out[..., 3:, 3:] = r
    out[..., 3:, :3] = skew(t[..., :3, 3]) @ r
    return out


def transform_wrench(wrench_a: ArrayLike, a2b: ArrayLike) -> NDArray[np.float64]:
    """Express a wrench given in frame A in frame B (moments about B's origin).

    Parameters
    ----------
    wrench_a : array-like, shape (..., 6)
        ``[F, M]`` [N, N·m] in A, moment about A's origin.
    a2b : array-like, shape (..., 4, 4)
        Pose of A in B.

    Returns
    -------
    wrench_b : ndarray, shape (..., 6)

    References
    ----------
    Thesis, section 3.3, equation 4.

    Examples
    --------
    A 1 N force along x applied at a point 1 m up the z axis of B:

    >>> a2b = np.eye(4); a2b[2, 3] = 1.0
    >>> transform_wrench([1, 0, 0, 0, 0, 0], a2b).tolist()
    [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    """
    w = as_wrench(wrench_a, "wrench_a")
    t = as_transforms(a2b, "a2b")
    r = t[..., :3, :3]
    p = t[..., :3, 3]
    f = np.einsum("...ij,...j->...i", r, w[..., :3])
    m = np.einsum("...ij,...j->...i", r, w[..., 3:]) + np.cross(p, f)
    return np.concatenate([f, m], axis=-1)


def force_jacobian(robot: RobotModel, q: ArrayLike, frame: Frame = "sensor",
                   compression: ArrayLike = 0.0) -> NDArray[np.float64]:
    """The thesis' force Jacobian from ``frame`` to base (eq. 4), shape (..., 6, 6).

    ``wrench_base = force_jacobian(robot, q) @ wrench_sensor``.
    """
    from surfid.robot.kinematics import forward_kinematics

    return wrench_transform_matrix(forward_kinematics(robot, q, frame, compression))


def geometric_jacobian(
    robot: RobotModel, q: ArrayLike, frame: Frame = "flange", compression: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """Geometric Jacobian of ``frame``'s origin, in base axes, w.r.t. joint angles.

    ``[v; w] = J @ qdot`` with v the linear velocity [m/s] of the frame origin
    and w the angular velocity [rad/s], both in base. The parallel-linkage
    map (``theta = theta_map @ q``) is included.

    Parameters
    ----------
    q : array-like, shape (..., 6)
        Joint angles [rad].

    Returns
    -------
    ndarray, shape (..., 6, 6)
    """
    q = as_joints(q)
    theta = robot.dh.thetas(q)
    shape = q.shape[:-1]
    z_axes = np.zeros((*shape, 6, 3))
    origins = np.zeros((*shape, 6, 3))
    z_axes[..., 0, 2] = 1.0
    for i in range(1, 6):
        rot, p = _chain(robot, theta, upto=i)
        z_axes[..., i, :] = rot[..., :, 2]
        origins[..., i, :] = p
    rot6, p6 = _chain(robot, theta, upto=6)
    f2 = frame2flange(robot, frame, compression)
    p_end = p6 + np.einsum("...ij,...j->...i", rot6, np.asarray(f2)[..., :3, 3])
    jt = np.zeros((*shape, 6, 6))
    jt[..., :3, :] = np.swapaxes(np.cross(z_axes, p_end[..., None, :] - origins), -1, -2)
    jt[..., 3:, :] = np.swapaxes(z_axes, -1, -2)
    return jt @ robot.dh.theta_map
