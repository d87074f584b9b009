"""Forward kinematics (standard Denavit–Hartenberg), vectorised over samples.

Frames (``docs/conventions.md``): ``base`` (frame 0), ``flange`` (frame 6),
``sensor`` (frame S: flange rotated about z6, plus an offset) and ``tcp`` (the
centre of the tool's tip ball, on z_S at the free length minus the spring
compression). Transforms follow the ``A2B`` naming: ``flange2base`` maps
flange coordinates to base coordinates.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_joints
from surfid.robot.model import RobotModel

Frame = Literal["flange", "sensor", "tcp"]
FRAMES: tuple[str, ...] = ("flange", "sensor", "tcp")


def dh_transforms(
    a: ArrayLike, alpha: ArrayLike, d: ArrayLike, theta: ArrayLike
) -> NDArray[np.float64]:
    """Standard DH link transforms ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``.

    Parameters
    ----------
    a, alpha, d, theta : array-like, broadcastable, shape (...)
        Link length [m], twist [rad], offset [m] and joint angle [rad].

    Returns
    -------
    transforms : ndarray, shape (..., 4, 4)

    References
    ----------
    Thesis, section 3.1, equation 2 and the general form of the matrix.
    """
    a, alpha, d, theta = np.broadcast_arrays(
        *(np.asarray(x, dtype=np.float64) for x in (a, alpha, d, theta))
    )
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    t = np.zeros((*theta.shape, 4, 4))
    t[..., 0, 0] = ct
    t[..., 0, 1] = -st * ca
    t[..., 0, 2] = st * sa
    t[..., 0, 3] = a * ct
    t[..., 1, 0] = st
    t[..., 1, 1] = ct * ca
    t[..., 1, 2] = -ct * sa
    t[..., 1, 3] = a * st
    t[..., 2, 1] = sa
    t[..., 2, 2] = ca
    t[..., 2, 3] = d
    t[..., 3, 3] = 1.0
    return t


def link_transforms(robot: RobotModel, q: ArrayLike) -> NDArray[np.float64]:
    """The six link transforms ``T(i-1 -> i)``, shape (..., 6, 4, 4), for joints q [rad]."""
    q = as_joints(q)
    dh = robot.dh
    return dh_transforms(dh.a, dh.alpha, dh.d, dh.thetas(q))


def _chain_components(robot: RobotModel, theta: NDArray[np.float64], upto: int = 6):
    """Axes x, y, z and origin p of frame ``upto`` in base, as lists of 3 arrays (...).

    Multiplies the DH factors column by column, component by component (no
    4x4 products): for each link ``R <- R Rz(theta) Rx(alpha)`` and
    ``p <- p + d z + a x_new``. Exact zeros and unit factors of the DH table
    (alpha = 0 or +-90 deg, a = 0, d = 0) skip their multiplications.
    """
    shape = theta.shape[:-1]
    dh = robot.dh
    zero = np.zeros(shape)
    one = np.ones(shape)
    x = [one, zero, zero]
    y = [zero, one, zero]
    z = [zero, zero, one]
    p = [zero, zero, zero]
    for i in range(upto):
        th = theta[..., i]
        c, s = np.cos(th), np.sin(th)
        alpha = float(dh.alpha[i])
        ca, sa = np.cos(alpha), np.sin(alpha)
        if abs(ca) < 1e-15:
            ca = 0.0
        if abs(sa) < 1e-15:
            sa = 0.0
        if float(dh.d[i]) != 0.0:
            di = float(dh.d[i])
            p = [p[k] + di * z[k] for k in range(3)]
        x_new = [c * x[k] + s * y[k] for k in range(3)]
        y_rot = [c * y[k] - s * x[k] for k in range(3)]
        if sa == 0.0:
            y_new = y_rot if ca == 1.0 else [ca * v for v in y_rot]
            z_new = z if ca == 1.0 else [ca * v for v in z]
        elif ca == 0.0:
            y_new = z if sa == 1.0 else [-v for v in z] if sa == -1.0 else [sa * v for v in z]
            z_new = ([-v for v in y_rot] if sa == 1.0 else y_rot if sa == -1.0
                     else [-sa * v for v in y_rot])
        else:
            y_new = [ca * y_rot[k] + sa * z[k] for k in range(3)]
            z_new = [ca * z[k] - sa * y_rot[k] for k in range(3)]
        if float(dh.a[i]) != 0.0:
            ai = float(dh.a[i])
            p = [p[k] + ai * x_new[k] for k in range(3)]
        x, y, z = x_new, y_new, z_new
    return x, y, z, p


def _chain(robot: RobotModel, theta: NDArray[np.float64], upto: int = 6):
    """Rotation (..., 3, 3) and position (..., 3) of frame ``upto`` in base."""
    x, y, z, p = _chain_components(robot, theta, upto)
    rot = np.stack([np.stack(x, -1), np.stack(y, -1), np.stack(z, -1)], axis=-1)
    return rot, np.stack(p, -1)


_CHUNK = 16384


def _fk_flange_into(robot: RobotModel, q: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """Flange poses of joints ``q`` (m, 6) written into ``out`` (m, 4, 4)."""
    tm, off = robot.dh.theta_map, robot.dh.theta_offset
    qt = q.T
    theta = np.empty((q.shape[0], 6))
    for i in range(6):
        col = theta[:, i]
        col[:] = off[i]
        for j in np.flatnonzero(tm[i]):
            col += tm[i, j] * qt[j] if tm[i, j] != 1.0 else qt[j]
    x, y, z, p = _chain_components(robot, theta)
    for col, vec in enumerate((x, y, z, p)):
        for row in range(3):
            out[:, row, col] = vec[row]
    out[:, 3, :3] = 0.0
    out[:, 3, 3] = 1.0


def tcp2sensor(robot: RobotModel, compression: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Transform from the tip-ball centre to frame S, shape (..., 4, 4).

    Parameters
    ----------
    compression : array-like, shape (...)
        Spring compression [m]; the tip moves towards the flange by this much.
    """
    c = np.asarray(compression, dtype=np.float64)
    t = np.zeros((*c.shape, 4, 4))
    t[..., 0, 0] = t[..., 1, 1] = t[..., 2, 2] = t[..., 3, 3] = 1.0
    t[..., 2, 3] = robot.tool.free_length - c
    return t


def frame2flange(
    robot: RobotModel, frame: Frame, compression: ArrayLike = 0.0
) -> NDArray[np.float64]:
    """Transform from ``frame`` to the flange, shape (..., 4, 4)."""
    if frame == "flange":
        return np.eye(4)
    s2f = robot.sensor.sensor2flange()
    if frame == "sensor":
        return s2f
    if frame == "tcp":
        return s2f @ tcp2sensor(robot, compression)
    raise ValueError(f"frame: expected one of {', '.join(FRAMES)}, got {frame!r}")


def forward_kinematics(
    robot: RobotModel,
    q: ArrayLike,
    frame: Frame = "flange",
    compression: ArrayLike = 0.0,
) -> NDArray[np.float64]:
    """Pose of a frame of the arm in the base frame.

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (..., 6)
        Joint angles [rad] (not motor radians: see
        :func:`surfid.robot.joints_from_motors`).
    frame : {"flange", "sensor", "tcp"}
        Which frame: frame 6, the sensor frame S, or the tip-ball centre.
    compression : array-like, shape (...), optional
        Spring compression [m], for ``frame="tcp"``.

    Returns
    -------
    frame2base : ndarray, shape (..., 4, 4)

    Examples
    --------
    At q = 0 the flange of the IRB-2000 is at (950, 0, 1585) mm (lab-setup.md):

    >>> from surfid.robot import load_robot
    >>> robot = load_robot("irb2000")
    >>> np.round(forward_kinematics(robot, np.zeros(6))[:3, 3] * 1000, 6).tolist()
    [950.0, 0.0, 1585.0]
    """
    q = as_joints(q)
    flat = q.reshape(-1, 6)
    out = np.empty((flat.shape[0], 4, 4))
    # chunks small enough for the working arrays to stay in cache
    f2f = None if frame == "flange" else frame2flange(robot, frame, compression)
    const = f2f is not None and f2f.shape == (4, 4)
    for start in range(0, flat.shape[0], _CHUNK):
        block = out[start : start + _CHUNK]
        _fk_flange_into(robot, flat[start : start + _CHUNK], block)
        if const:
            block[:] = block @ f2f
    out = out.reshape(*q.shape[:-1], 4, 4)
    if f2f is not None and not const:
        out = out @ f2f
    return out


def wrist_transforms(robot: RobotModel, q: ArrayLike) -> NDArray[np.float64]:
    """Poses of frames 1..6 in base, shape (..., 6, 4, 4) (cumulative products)."""
    links = link_transforms(robot, q)
    out = np.empty_like(links)
    acc = links[..., 0, :, :]
    out[..., 0, :, :] = acc
    for i in range(1, 6):
        acc = acc @ links[..., i, :, :]
        out[..., i, :, :] = acc
    return out
