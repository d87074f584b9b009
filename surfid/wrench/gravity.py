"""Gravity compensation of the wrist force/torque sensor, and raw-axis conversion.

Wrenches are ordered ``[Fx, Fy, Fz, Mx, My, Mz]`` (force first) [N, N·m]. A
wrench "in S" is expressed in the axes of the right-handed sensor frame S with
the moment about S's origin. Everything is vectorised over leading sample axes
(``q`` (..., 6), ``wrench`` (..., 6)).

The sensor measures the wrench exerted on it by everything beyond it: the
payload's gravity plus the contact. It was zeroed at the reset pose, so a log
holds ``true - reset`` (``ProbeLog.wrench``). The contact wrench is therefore

.. math::

    w_{contact} = w_{measured} + w_{reset} - w_{gravity}(q) - w_{offset}

with ``w_gravity(q) = [m R^T g; c x (m R^T g)]`` (``R`` the orientation of S
in base, ``g = (0, 0, -g)`` in base, ``c`` the centre of gravity in S) and
``w_offset`` whatever bias remains (see :mod:`surfid.wrench.bias`).
:func:`gravcomp_thesis` reproduces the thesis' own procedure (Appendix A.3)
for comparison. Conventions and the calibration procedure: ``docs/wrench.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_joints, as_wrench
from surfid.robot.jacobian import force_jacobian, transform_wrench, wrench_transform_matrix
from surfid.robot.kinematics import forward_kinematics, tcp2sensor
from surfid.robot.model import Payload, RobotModel

WRENCH_LABELS = ("fx", "fy", "fz", "mx", "my", "mz")
"""Component names, in the order used throughout surfid."""


def _payload(robot: RobotModel, payload: Payload | None) -> Payload:
    return robot.payload if payload is None else payload


def gravity_in_sensor(
    robot: RobotModel, q: ArrayLike, gravity: float | None = None
) -> NDArray[np.float64]:
    """Gravitational acceleration expressed in S, ``R_S^T (0, 0, -g)``.

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (..., 6)
        Joint angles [rad].
    gravity : float, optional
        Magnitude [m/s²]; default ``robot.payload.gravity``.

    Returns
    -------
    g_sensor : ndarray, shape (..., 3)
        [m/s²] in the axes of S.

    Examples
    --------
    At the thesis' reset pose (q5 = 90°) the tool points down, so gravity
    acts along +z_S:

    >>> from surfid.robot import load_robot
    >>> robot = load_robot("irb2000")
    >>> q = np.radians([0, 0, 0, 0, 90, 0])
    >>> (np.round(gravity_in_sensor(robot, q), 9) + 0.0).tolist()
    [0.0, 0.0, 9.81]
    """
    q = as_joints(q)
    g = robot.payload.gravity if gravity is None else float(gravity)
    rot = forward_kinematics(robot, q, "sensor")[..., :3, :3]
    # R^T (0, 0, -g) is -g times the third row of R
    return -g * rot[..., 2, :]


def _gravity_wrench_from_g(payload: Payload, g_sensor: NDArray[np.float64]):
    f = payload.mass * g_sensor
    m = np.cross(np.broadcast_to(payload.cog, f.shape), f)
    return np.concatenate([f, m], axis=-1)


def gravity_wrench(
    robot: RobotModel, q: ArrayLike, payload: Payload | None = None
) -> NDArray[np.float64]:
    """Wrench of the payload's weight on the sensor, in S.

    ``F_S = m R_S^T g_base`` and ``M_S = cog x F_S`` (moments about S's origin).

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (..., 6)
        Joint angles [rad].
    payload : Payload, optional
        Mass, COG (in S) and g; default ``robot.payload``.

    Returns
    -------
    wrench_sensor : ndarray, shape (..., 6)
        [N, N·m] in S.

    Examples
    --------
    At q = 0 the tool points along base +x; 7 kg with the COG 139 mm out:

    >>> from surfid.robot import load_robot
    >>> robot = load_robot("irb2000")
    >>> (np.round(gravity_wrench(robot, np.zeros(6)), 3) + 0.0).tolist()
    [-48.557, 48.557, 0.0, -6.749, -6.749, 0.0]
    """
    p = _payload(robot, payload)
    return _gravity_wrench_from_g(p, gravity_in_sensor(robot, q, p.gravity))


def reset_wrench(robot: RobotModel, payload: Payload | None = None) -> NDArray[np.float64]:
    """The wrench the sensor saw when it was zeroed, in S, shape (6,).

    Gravity of the payload at ``robot.sensor.reset_joints``; for the thesis
    cell ``(0, 0, m g, 0, 0, 0)``.

    Examples
    --------
    >>> from surfid.robot import load_robot
    >>> (np.round(reset_wrench(load_robot("irb2000")), 9) + 0.0).tolist()
    [0.0, 0.0, 68.67, 0.0, 0.0, 0.0]
    """
    return gravity_wrench(robot, robot.sensor.reset_joints, payload)


def _offset(offset: ArrayLike | None) -> NDArray[np.float64] | float:
    return 0.0 if offset is None else as_wrench(offset, "offset")


def compensate_gravity(
    robot: RobotModel,
    q: ArrayLike,
    wrench_s: ArrayLike,
    payload: Payload | None = None,
    offset: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Contact wrench in S from a reset-zeroed measurement.

    ``contact = measured + reset_wrench - gravity_wrench(q) - offset``.

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (..., 6)
        Joint angles [rad].
    wrench_s : array-like, shape (..., 6)
        Measured wrench [N, N·m] in S, zeroed at the reset pose (as in
        ``ProbeLog.wrench``).
    payload : Payload, optional
        Default ``robot.payload``.
    offset : array-like, shape (6,) or (..., 6), optional
        Remaining sensor bias in S beyond the reset convention [N, N·m], e.g.
        from :func:`surfid.calibration.fit_payload` or the drift estimate of
        :func:`surfid.calibration.estimate_bias_drift`.

    Returns
    -------
    contact_sensor : ndarray, shape (..., 6)
        Wrench exerted by the contact on the sensor [N, N·m], in S, moments
        about S's origin. A push back along the tool axis gives negative fz.

    References
    ----------
    Thesis, section 3.4 and Appendix A.3 (``gravcomp.m``).

    Examples
    --------
    In free air the contact wrench is zero whatever the pose:

    >>> from surfid.robot import load_robot
    >>> robot = load_robot("irb2000")
    >>> q = np.radians([[0, 0, 0, 0, 0, 0], [10, 20, -5, 30, 60, 90]])
    >>> measured = gravity_wrench(robot, q) - reset_wrench(robot)
    >>> bool(np.allclose(compensate_gravity(robot, q, measured), 0.0, atol=1e-12))
    True
    """
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    p = _payload(robot, payload)
    return w + reset_wrench(robot, p) - gravity_wrench(robot, q, p) - _offset(offset)


def tip_compression(robot: RobotModel, contact_sensor: ArrayLike) -> NDArray[np.float64]:
    """Spring compression [m], shape (...), from the axial contact force.

    The pen's spring carries the axial part of the contact force; a push back
    along the tool reads as negative fz, so ``compression = max(-fz, 0) / k``.
    """
    w = as_wrench(contact_sensor, "contact_sensor")
    return np.maximum(-w[..., 2], 0.0) / robot.tool.spring_constant


def contact_wrench_at_tip(
    robot: RobotModel,
    q: ArrayLike,
    wrench_s: ArrayLike,
    payload: Payload | None = None,
    offset: ArrayLike | None = None,
    compression: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Contact wrench with the moment about the tip-ball centre, in S's axes.

    ``M_tip = M_S - p x F`` with ``p`` the tip-ball centre in S (free length
    minus the spring compression along z_S).

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (..., 6)
        Joint angles [rad].
    wrench_s : array-like, shape (..., 6)
        Measured wrench in S, reset-zeroed [N, N·m].
    payload, offset :
        As in :func:`compensate_gravity`.
    compression : array-like, shape (...), optional
        Spring compression [m]; default from the axial contact force
        (:func:`tip_compression`).

    Returns
    -------
    contact_tcp : ndarray, shape (..., 6)
        [N, N·m]; a pure force at the tip has zero moment here.
    """
    contact = compensate_gravity(robot, q, wrench_s, payload, offset)
    c = tip_compression(robot, contact) if compression is None else compression
    sensor2tcp = np.linalg.inv(tcp2sensor(robot, c))
    return transform_wrench(contact, sensor2tcp)


def contact_wrench_in_base(
    robot: RobotModel,
    q: ArrayLike,
    wrench_s: ArrayLike,
    payload: Payload | None = None,
    offset: ArrayLike | None = None,
    about: str = "base",
    compression: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Contact wrench in the base axes.

    Parameters
    ----------
    robot, q, wrench_s, payload, offset :
        As in :func:`compensate_gravity`.
    about : {"base", "sensor", "tcp"}
        Point the moment is taken about: the base origin (the thesis' force
        Jacobian, eq. 4), the origin of S, or the tip-ball centre.
    compression : array-like, shape (...), optional
        Spring compression [m] for ``about="tcp"`` (default from the force).

    Returns
    -------
    contact_base : ndarray, shape (..., 6)
        [N, N·m] in base axes.

    References
    ----------
    Thesis, section 3.3, equation 4.
    """
    q = as_joints(q)
    contact = compensate_gravity(robot, q, wrench_s, payload, offset)
    if about == "base":
        return np.einsum("...ij,...j->...i", force_jacobian(robot, q, "sensor"), contact)
    s2b = forward_kinematics(robot, q, "sensor")
    if about == "sensor":
        rot_only = s2b.copy()
        rot_only[..., :3, 3] = 0.0
        return transform_wrench(contact, rot_only)
    if about == "tcp":
        at_tip = contact_wrench_at_tip(robot, q, wrench_s, payload, offset, compression)
        rot_only = s2b.copy()
        rot_only[..., :3, 3] = 0.0
        return transform_wrench(at_tip, rot_only)
    raise ValueError(f"about: expected 'base', 'sensor' or 'tcp', got {about!r}")


def wrench_from_raw(robot: RobotModel, raw: ArrayLike) -> NDArray[np.float64]:
    """Raw sensor readings (left-handed axes, raw torque unit) to S [N, N·m].

    Multiplies by ``robot.sensor.raw_signs`` (for the JR3: negate fy and my,
    N·dm -> N·m). Readers normally do this; :func:`gravcomp_thesis` works on
    raw values.

    Examples
    --------
    >>> from surfid.robot import load_robot
    >>> wrench_from_raw(load_robot("irb2000"), [1, 2, 3, 10, 20, 30]).tolist()
    [1.0, -2.0, 3.0, 1.0, -2.0, 3.0]
    """
    return as_wrench(raw, "raw") * robot.sensor.raw_signs


def raw_from_wrench(robot: RobotModel, wrench_s: ArrayLike) -> NDArray[np.float64]:
    """Inverse of :func:`wrench_from_raw`."""
    return as_wrench(wrench_s, "wrench_s") / robot.sensor.raw_signs


def gravcomp_thesis(
    robot: RobotModel, q: ArrayLike, raw_fm: ArrayLike, mg: float = 70.0
) -> NDArray[np.float64]:
    """The thesis' ``gravcomp.m`` (Appendix A.3), step by step, on raw readings.

    Kept for comparison with :func:`compensate_gravity`. It assumes, as the
    thesis does, that the sensor was reset where gravity acts along +z_S only
    and that the raw axes are left-handed with moments in N·dm; distances are
    in mm and moments in N·mm inside. The Jacobians the listing calls but does
    not print are read as the thesis' eq. 4 (section 3.3):

    - ``jacobianOTP``: force Jacobian from the point TP (the payload's COG,
      axes of S) to base, ``[[R, 0], [P x R, R]]``;
    - ``jacobianTPOTP``: the same with ``P = 0`` (rotation only), so its
      inverse re-expresses a base-axes force at TP in TP's axes;
    - ``jacobianOS``: force Jacobian from S to base.

    Steps: make the axes right-handed (negate fy, my); add ``mg`` to fz (undo
    the reset); N·dm -> N·mm; a force ``mg`` along base +z at the COG (the
    force "to prevent" gravity) is mapped to S and added; back to left-handed
    axes and N·dm.

    Parameters
    ----------
    robot : RobotModel
        Kinematics and the COG position (``robot.payload.cog``); the payload
        mass is **not** used (``mg`` is).
    q : array-like, shape (..., 6)
        Joint angles [rad].
    raw_fm : array-like, shape (..., 6)
        ``[fx fy fz mx my mz]`` as read: N and N·dm, left-handed axes,
        zeroed at the reset pose.
    mg : float
        Weight of the end-effector [N] (the listing's default is 70).

    Returns
    -------
    ndarray, shape (..., 6)
        Compensated reading, in the same raw convention.

    References
    ----------
    Thesis, section 3.4 and Appendix A.3.
    """
    fm, q = np.broadcast_arrays(as_wrench(raw_fm, "raw_fm"), as_joints(q))
    fm = fm.copy()
    # Make force coord. syst. right oriented (left oriented from the start)
    fm[..., 1] = -fm[..., 1]
    fm[..., 4] = -fm[..., 4]
    # add mg to fz (because the sensor is zeroed in this direction)
    fm[..., 2] = fm[..., 2] + mg
    # Convert from Ndm to Nmm
    fm[..., 3:] = fm[..., 3:] * 100.0
    # Poses in mm, as the thesis' T0S
    t0s = forward_kinematics(robot, q, "sensor")
    t0s[..., :3, 3] *= 1000.0
    s2tp = np.eye(4)
    s2tp[:3, 3] = robot.payload.cog * 1000.0
    t0tp = t0s @ s2tp
    t0tp_rot = t0tp.copy()
    t0tp_rot[..., :3, 3] = 0.0
    # Force to prevent grav. force
    fgrav = np.array([0.0, 0.0, mg, 0.0, 0.0, 0.0])
    fgrav = np.broadcast_to(fgrav, fm.shape)[..., None]
    ftp = np.linalg.solve(wrench_transform_matrix(t0tp_rot), fgrav)
    fcomp = wrench_transform_matrix(t0tp) @ ftp
    fs = np.linalg.solve(wrench_transform_matrix(t0s), fcomp)[..., 0]
    fm = fm + fs
    # Make force coord. syst. left oriented again
    fm[..., 1] = -fm[..., 1]
    fm[..., 4] = -fm[..., 4]
    # Convert from Nmm to Ndm
    fm[..., 3:] = fm[..., 3:] / 100.0
    return fm


__all__ = [
    "WRENCH_LABELS",
    "compensate_gravity",
    "contact_wrench_at_tip",
    "contact_wrench_in_base",
    "gravcomp_thesis",
    "gravity_in_sensor",
    "gravity_wrench",
    "raw_from_wrench",
    "reset_wrench",
    "tip_compression",
    "wrench_from_raw",
]
