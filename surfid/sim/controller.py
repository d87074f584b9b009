"""The thesis' force controller at 5 ms, its trajectories and scalar kinematics.

What runs every controller sample (thesis chapter 6 and Appendix A.5; the
choices the thesis leaves open are stated in ``docs/simulator.md``):

1. gravity compensation of the sensor reading with the robot file's payload
   (thesis 3.4), then a first-order low-pass filter on the forces;
2. direct force PI control along the tool axis with the variable proportional
   part ``varK = K (-atan(Fz)/pi + 1/2)`` (thesis eq. 7; the scheduled gain
   multiplies the error before the integrator, so a change of gain moves
   nothing); with no contact this is the search along z (``translz.m``);
3. reorientation ``T roty(alfa) rotx(-beta)`` with ``alfa = atan(Fx/Fz)`` and
   ``beta = atan(Fy/Fz)`` while ``2 N < -Fz < 8 N`` (``orientarm.m``), scaled
   by ``h / reorient_time`` per sample so the loop is stable with the joints'
   lag, and taken about the estimated (compressed) tip;
4. the trajectory overlaid as feed-forward: its Cartesian increments are added
   to the commanded tool pose;
5. inverse kinematics seeded with the previous solution, a first-order
   low-pass filter on the joint references and the ``limitedjoints.m`` checks
   (the last valid references are kept if a limit or the speed limit is
   violated; every such sample is recorded).

The analytic FK/IK of :mod:`surfid.robot` are vectorised and cost 0.1–1 ms for
one pose; :class:`ScalarArm` is a pure-Python single-pose path (same
formulas, tested against them) that the 16 000-step loop can afford.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.errors import SurfidError, UnreachablePoseError
from surfid.robot.model import RobotModel
from surfid.units import DEG, MM

THESIS_START = (0.0, 0.0, 0.0, math.pi / 2, math.pi / 2, 0.0)
"""The thesis' start pose q = (0, 0, 0, 90°, 90°, 0) [rad]."""


class TrajectoryFileError(SurfidError, ValueError):
    """A waypoint file is invalid; the message names the file and line."""


# --------------------------------------------------------------------------
# scalar kinematics


def _chain(consts, th, upto):
    """Columns x, y, z and origin p of frame ``upto`` (scalar DH, as kinematics._chain).

    ``consts[i] = (a, d, ca, sa, kind)``; ``kind`` 0, 1, -1 mark twists of 0,
    +90° and -90° (then the rotation about x is a permutation), 2 any other.
    """
    x0, x1, x2 = 1.0, 0.0, 0.0
    y0, y1, y2 = 0.0, 1.0, 0.0
    z0, z1, z2 = 0.0, 0.0, 1.0
    p0 = p1 = p2 = 0.0
    cos, sin = math.cos, math.sin
    for i in range(upto):
        a, d, ca, sa, kind = consts[i]
        c = cos(th[i])
        s = sin(th[i])
        if d:
            p0 += d * z0
            p1 += d * z1
            p2 += d * z2
        xn0 = c * x0 + s * y0
        xn1 = c * x1 + s * y1
        xn2 = c * x2 + s * y2
        yr0 = c * y0 - s * x0
        yr1 = c * y1 - s * x1
        yr2 = c * y2 - s * x2
        if kind == 0:
            y0, y1, y2 = yr0, yr1, yr2
        elif kind == 1:
            y0, y1, y2, z0, z1, z2 = z0, z1, z2, -yr0, -yr1, -yr2
        elif kind == -1:
            y0, y1, y2, z0, z1, z2 = -z0, -z1, -z2, yr0, yr1, yr2
        else:
            y0, y1, y2, z0, z1, z2 = (ca * yr0 + sa * z0, ca * yr1 + sa * z1, ca * yr2 + sa * z2,
                                      ca * z0 - sa * yr0, ca * z1 - sa * yr1, ca * z2 - sa * yr2)
        x0, x1, x2 = xn0, xn1, xn2
        if a:
            p0 += a * x0
            p1 += a * x1
            p2 += a * x2
    return (x0, x1, x2), (y0, y1, y2), (z0, z1, z2), (p0, p1, p2)


def _twist_kind(alpha: float) -> int:
    if abs(math.sin(alpha)) < 1e-15 and math.cos(alpha) > 0:
        return 0
    if abs(math.cos(alpha)) < 1e-12:
        return 1 if math.sin(alpha) > 0 else -1
    return 2


class ScalarArm:
    """Single-pose forward and inverse kinematics in plain Python floats.

    Same conventions as :func:`surfid.robot.forward_kinematics` and
    :func:`surfid.robot.inverse_kinematics` (standard DH with ``theta_map``,
    sensor frame S, tip-ball centre on z_S); about 20 times faster per pose.
    Poses are returned as the three axis columns and the origin, each a
    3-tuple, in base coordinates [m].

    Parameters
    ----------
    robot : RobotModel
        An arm with the spherical-wrist structure the analytic IK supports.

    Examples
    --------
    >>> from surfid.robot import load_robot
    >>> arm = ScalarArm(load_robot("irb2000"))
    >>> x, y, z, o = arm.sensor_pose(THESIS_START)
    >>> [round(v * 1000, 6) + 0.0 for v in o], [round(v, 9) + 0.0 for v in z]
    ([850.0, 100.0, 1585.0], [0.0, 1.0, 0.0])
    """

    def __init__(self, robot: RobotModel) -> None:
        from surfid.robot.ik import check_ik_structure

        dh = robot.dh
        self.consts = tuple(
            (float(dh.a[i]), float(dh.d[i]), math.cos(dh.alpha[i]), math.sin(dh.alpha[i]),
             _twist_kind(float(dh.alpha[i])))
            for i in range(6)
        )
        tm = np.asarray(dh.theta_map)
        self.theta_rows = tuple(
            tuple((j, float(tm[i, j])) for j in range(6) if tm[i, j] != 0.0) for i in range(6)
        )
        inv = np.linalg.inv(tm)
        self.joint_rows = tuple(
            tuple((j, float(inv[i, j])) for j in range(6) if abs(inv[i, j]) > 1e-15)
            for i in range(6)
        )
        self.theta_offset = tuple(float(v) for v in dh.theta_offset)
        self.theta_pairs = tuple(zip(self.theta_rows, self.theta_offset, strict=True))
        rz = robot.sensor.rotation_z
        self.cz, self.sz = math.cos(rz), math.sin(rz)
        self.offset = tuple(float(v) for v in robot.sensor.offset)
        self.free_length = robot.tool.free_length
        try:
            check_ik_structure(robot)
            self.ik_ok = True
        except SurfidError:
            self.ik_ok = False
        # IK constants (surfid.robot.ik)
        a, d, al = dh.a, dh.d, dh.alpha
        self.sa1 = float(np.sign(np.sin(al[0])))
        self.s_req = -(float(d[1]) + float(d[2])) * self.sa1
        self.a1, self.d1, self.a2 = float(a[0]), float(d[0]), float(a[1])
        sa3 = float(np.sign(np.sin(al[2])))
        l3x, l3y = float(a[2]), -sa3 * float(d[3])
        self.l3 = math.hypot(l3x, l3y)
        self.phi = math.atan2(l3y, l3x)
        self.s4 = float(np.sign(np.sin(al[3])))
        self.s5 = float(np.sign(np.sin(al[4])))
        ca6, sa6 = math.cos(al[5]), math.sin(al[5])
        self.v6 = (float(a[5]), sa6 * float(d[5]), ca6 * float(d[5]))

    def thetas(self, q) -> list[float]:
        """DH joint angles [rad] from joint angles ``q`` (6 floats)."""
        out = []
        for row, off in self.theta_pairs:
            v = off
            for j, c in row:
                v += c * q[j]
            out.append(v)
        return out

    def flange_pose(self, q):
        """Flange (frame 6) pose: ``(x, y, z, origin)`` 3-tuples in base."""
        return _chain(self.consts, self.thetas(q), 6)

    def sensor_pose(self, q):
        """Pose of the sensor frame S: ``(x, y, z, origin)`` 3-tuples in base."""
        x, y, z, p = _chain(self.consts, self.thetas(q), 6)
        cz, sz = self.cz, self.sz
        xs = (cz * x[0] + sz * y[0], cz * x[1] + sz * y[1], cz * x[2] + sz * y[2])
        ys = (cz * y[0] - sz * x[0], cz * y[1] - sz * x[1], cz * y[2] - sz * x[2])
        o0, o1, o2 = self.offset
        org = (p[0] + x[0] * o0 + y[0] * o1 + z[0] * o2,
               p[1] + x[1] * o0 + y[1] * o1 + z[1] * o2,
               p[2] + x[2] * o0 + y[2] * o1 + z[2] * o2)
        return xs, ys, z, org

    def tcp_pose(self, q, compression: float = 0.0):
        """Pose of the tip-ball centre (axes of S): ``(x, y, z, origin)``."""
        xs, ys, z, o = self.sensor_pose(q)
        ln = self.free_length - compression
        return xs, ys, z, (o[0] + ln * z[0], o[1] + ln * z[1], o[2] + ln * z[2])

    def ik_tcp(self, x, y, z, p, seed, config: tuple[int, int, int]):
        """Joint angles [rad] placing the unloaded TCP at pose ``(x, y, z, p)``.

        Parameters
        ----------
        x, y, z, p : 3-tuples
            Axes (columns) and origin of the desired TCP pose in base [m].
        seed : sequence of 6 floats
            Each joint is shifted by a multiple of 2 pi to lie nearest to it.
        config : (shoulder, elbow, wrist), each +1 or -1
            The branch (see :class:`surfid.robot.Config`).

        Returns
        -------
        list of 6 floats, or None if the pose is out of reach.
        """
        cz, sz = self.cz, self.sz
        # flange axes: R6 = R_tcp Rz(-rz)
        x6 = (cz * x[0] - sz * y[0], cz * x[1] - sz * y[1], cz * x[2] - sz * y[2])
        y6 = (sz * x[0] + cz * y[0], sz * x[1] + cz * y[1], sz * x[2] + cz * y[2])
        z6 = z
        o0, o1, o2 = self.offset
        o2 += self.free_length
        p6 = (p[0] - x6[0] * o0 - y6[0] * o1 - z6[0] * o2,
              p[1] - x6[1] * o0 - y6[1] * o1 - z6[1] * o2,
              p[2] - x6[2] * o0 - y6[2] * o1 - z6[2] * o2)
        v0, v1, v2 = self.v6
        px = p6[0] - x6[0] * v0 - y6[0] * v1 - z6[0] * v2
        py = p6[1] - x6[1] * v0 - y6[1] * v1 - z6[1] * v2
        pz = p6[2] - x6[2] * v0 - y6[2] * v1 - z6[2] * v2
        shoulder, elbow, wrist = config
        r = math.hypot(px, py)
        if r < abs(self.s_req) - 1e-9:
            return None
        ratio = max(-1.0, min(1.0, self.s_req / r)) if r > 0 else 0.0
        asn = math.asin(ratio)
        phi0 = math.atan2(py, px)
        t1 = phi0 - asn if shoulder > 0 else phi0 - math.pi + asn
        c1, s1 = math.cos(t1), math.sin(t1)
        bx = c1 * px + s1 * py - self.a1
        by = self.sa1 * (pz - self.d1)
        a2, l3 = self.a2, self.l3
        dd = (bx * bx + by * by - a2 * a2 - l3 * l3) / (2 * a2 * l3)
        if abs(dd) > 1 + 1e-12:
            return None
        gamma = elbow * math.acos(max(-1.0, min(1.0, dd)))
        t2 = math.atan2(by, bx) - math.atan2(l3 * math.sin(gamma), a2 + l3 * math.cos(gamma))
        t3 = gamma - self.phi
        th = [t1, t2, t3, 0.0, 0.0, 0.0]
        a3x, a3y, a3z, _ = _chain(self.consts, th, 3)
        zc0 = a3x[0] * z6[0] + a3x[1] * z6[1] + a3x[2] * z6[2]
        zc1 = a3y[0] * z6[0] + a3y[1] * z6[1] + a3y[2] * z6[2]
        zc2 = a3z[0] * z6[0] + a3z[1] * z6[1] + a3z[2] * z6[2]
        c5 = -self.s4 * self.s5 * zc2
        sn5 = wrist * math.hypot(zc0, zc1)
        th[4] = math.atan2(sn5, c5)
        w = wrist * self.s5
        th[3] = 0.0 if abs(sn5) < 1e-9 else math.atan2(w * zc1, w * zc0)
        a5x, a5y, _, _ = _chain(self.consts, th, 5)
        th[5] = math.atan2(a5y[0] * x6[0] + a5y[1] * x6[1] + a5y[2] * x6[2],
                           a5x[0] * x6[0] + a5x[1] * x6[1] + a5x[2] * x6[2])
        q = []
        for (row, sd) in zip(self.joint_rows, seed, strict=True):
            v = sum(c * (th[j] - self.theta_offset[j]) for j, c in row)
            q.append(v - 2 * math.pi * round((v - sd) / (2 * math.pi)))
        return q

    def config_of(self, robot: RobotModel, q) -> tuple[int, int, int]:
        """The IK branch ``(shoulder, elbow, wrist)`` that contains joints ``q``."""
        from surfid.robot import forward_kinematics, inverse_kinematics

        qa = np.asarray(q, dtype=np.float64)
        res = inverse_kinematics(robot, forward_kinematics(robot, qa, "tcp"), "tcp", seed=qa)
        err = np.linalg.norm(np.nan_to_num(res.q - qa, nan=1e9), axis=-1)
        k = int(np.argmin(np.where(res.reachable, err, np.inf)))
        if not res.reachable[k] or err[k] > 1e-6:
            raise UnreachablePoseError(
                f"joints {np.round(np.degrees(qa), 3).tolist()} deg: no IK branch reproduces them "
                "(singular pose?)")
        c = res.configs[k]
        return (c.shoulder, c.elbow, c.wrist)


# --------------------------------------------------------------------------
# trajectories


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


def hold_trajectory(robot: RobotModel, *, q_start: ArrayLike = THESIS_START,
                    duration: float = 10.0, approach_speed: float = 0.0) -> Trajectory:
    """Stay at the start pose with force control on (thesis 6.1: search and reorient).

    Parameters
    ----------
    duration : float
        [s] after contact (the trajectory waits for contact first).
    approach_speed : float
        Guarded approach speed [m/s] (0: the thesis' PI search).
    """
    h = robot.dynamics.sample_time
    m = int(round(duration / h)) + 1
    t0 = _start_pose(robot, q_start)
    wait = np.zeros(m, bool)
    wait[0] = True
    return Trajectory(name="hold", h=h, tcp2base=np.broadcast_to(t0, (m, 4, 4)),
                      force_control=np.ones(m, bool), wait=wait,
                      q_start=np.asarray(q_start, float), approach_speed=approach_speed,
                      meta={"kind": "hold", "duration": duration,
                            "approach_speed": approach_speed})


def circle_trajectory(
    robot: RobotModel,
    *,
    radius: float = 0.150,
    period: float = 80.0,
    speed: float = 1.0,
    turns: float = 1.0,
    q_start: ArrayLike = THESIS_START,
    center_direction: ArrayLike = (-1.0, 0.0, 0.0),
    wait_for_contact: bool = False,
    approach_speed: float = 0.0,
) -> Trajectory:
    """The thesis circle: radius 150 mm from the start pose in 80 s (section 6.2).

    The circle lies in the plane perpendicular to the tool axis at the start
    pose and passes through the start TCP; its centre is ``radius`` away along
    ``center_direction`` (made perpendicular to the tool axis; default base
    -x, so with the tool along base +y the circle spans base x and z). The
    orientation stays that of the start pose. Force control is on
    throughout; the thesis starts the circle at once, while the tool is still
    searching for the surface (``wait_for_contact=True`` starts it on
    contact instead).

    Parameters
    ----------
    radius : float
        [m].
    period : float
        Time for one turn at ``speed = 1`` [s].
    speed : float
        Speed factor (2: twice as fast, thesis Figure 31).
    turns : float
        Number of turns.
    q_start : array-like, shape (6,)
        [rad].
    center_direction : array-like, shape (3,)
        Direction from the start TCP to the circle's centre, base axes.
    wait_for_contact : bool
        Hold the trajectory at its start until contact.
    approach_speed : float
        With ``wait_for_contact``: guarded approach speed [m/s] (0: the
        thesis' PI search, about 4 mm/s).

    Returns
    -------
    Trajectory
    """
    if not (radius > 0 and period > 0 and speed > 0 and turns > 0):
        raise ValueError("circle: radius, period, speed and turns must be positive")
    h = robot.dynamics.sample_time
    t0 = _start_pose(robot, q_start)
    z0 = t0[:3, 2]
    d = np.asarray(center_direction, dtype=np.float64)
    d = d - (d @ z0) * z0
    if np.linalg.norm(d) < 1e-9:
        raise ValueError("center_direction: must not be parallel to the tool axis")
    d /= np.linalg.norm(d)
    center = t0[:3, 3] + radius * d
    u = -d
    e = np.cross(z0, u)
    t_total = turns * period / speed
    m = int(round(t_total / h)) + 1
    theta = 2 * np.pi * turns * np.minimum(np.arange(m) * h / t_total, 1.0)
    pos = center + radius * (np.cos(theta)[:, None] * u + np.sin(theta)[:, None] * e)
    rot = np.broadcast_to(t0[:3, :3], (m, 3, 3))
    wait = np.zeros(m, bool)
    wait[0] = wait_for_contact
    return Trajectory(
        name="circle", h=h, tcp2base=_poses(rot, pos), force_control=np.ones(m, bool),
        wait=wait, q_start=np.asarray(q_start, float), overlay="base",
        approach_speed=approach_speed,
        meta={"kind": "circle", "radius": radius, "period": period, "speed": speed,
              "turns": turns, "center": center.tolist(), "wait_for_contact": wait_for_contact,
              "approach_speed": approach_speed},
    )


def _smooth(n: int) -> NDArray[np.float64]:
    """Cosine blend from 0 to 1 over n steps (n >= 1), excluding 0, including 1."""
    s = np.arange(1, n + 1) / n
    return 0.5 - 0.5 * np.cos(np.pi * s)


def raster_trajectory(
    robot: RobotModel,
    *,
    q_start: ArrayLike = THESIS_START,
    start_offset: ArrayLike = (0.0, 0.0, -0.05),
    line_direction: ArrayLike = (0.0, 0.0, 1.0),
    step_direction: ArrayLike = (-1.0, 0.0, 0.0),
    line_length: float = 0.10,
    lines: ArrayLike | None = None,
    n_lines: int = 3,
    spacing: float = 0.04,
    speed: float = 0.010,
    lift: float = 0.010,
    lift_time: float = 1.0,
    transfer_speed: float = 0.030,
    settle: float = 1.0,
    approach_speed: float = 0.020,
) -> Trajectory:
    """Raster (serpentine) lines over a patch, with lift-off and re-approach.

    Directions are in base axes and are projected onto the plane
    perpendicular to the start tool axis; offsets are relative to the start
    TCP. Each line: wait for contact (the search runs under force control),
    settle, sweep at ``speed`` under force control; then force control off,
    lift off by ``lift`` along the tool axis, move to the next line's start.
    The trajectory is overlaid in the tool frame (``overlay="tool"``), so the
    sweeps follow the estimated tangent plane.

    Parameters
    ----------
    start_offset : array-like, shape (3,)
        Start of the first line relative to the start TCP [m].
    line_direction, step_direction : array-like, shape (3,)
        Sweep and step directions (base axes).
    line_length : float
        [m].
    lines : array-like of float, optional
        Offsets of the lines along ``step_direction`` [m]; default
        ``spacing * arange(n_lines)``.
    speed, transfer_speed : float
        Sweep and transfer speed [m/s].
    lift : float
        Lift-off distance [m].
    lift_time, settle : float
        Duration of the lift-off and of the dwell after contact [s].
    approach_speed : float
        Speed of the guarded approach to each line [m/s] (0: the thesis' PI
        search, about 4 mm/s).

    Returns
    -------
    Trajectory
    """
    h = robot.dynamics.sample_time
    t0 = _start_pose(robot, q_start)
    z0 = t0[:3, 2]

    def tangent(v, name):
        v = np.asarray(v, dtype=np.float64)
        v = v - (v @ z0) * z0
        if np.linalg.norm(v) < 1e-9:
            raise ValueError(f"{name}: must not be parallel to the tool axis")
        return v / np.linalg.norm(v)

    ld, sd = tangent(line_direction, "line_direction"), tangent(step_direction, "step_direction")
    offs = spacing * np.arange(n_lines) if lines is None else np.asarray(lines, float).reshape(-1)
    if offs.size < 1 or not (line_length > 0 and speed > 0 and transfer_speed > 0):
        raise ValueError("raster: need at least one line and positive lengths and speeds")
    p = t0[:3, 3].copy()
    pos, fc, wait = [p.copy()], [True], [False]

    def move(target, duration, force):
        nonlocal p
        n = max(1, int(round(duration / h)))
        start = p.copy()
        blend = _smooth(n) if not force else np.arange(1, n + 1) / n
        for s in blend:
            pos.append(start + s * (target - start))
            fc.append(force)
            wait.append(False)
        p = target.copy()

    def dwell(duration, force, wait_first=False):
        n = max(1, int(round(duration / h)))
        for i in range(n):
            pos.append(p.copy())
            fc.append(force)
            wait.append(wait_first and i == 0)

    origin = p + np.asarray(start_offset, dtype=np.float64)
    first = origin + offs[0] * sd
    if np.linalg.norm(first - p) > 1e-9:
        move(first, np.linalg.norm(first - p) / transfer_speed, False)
    direction = 1.0
    for i, off in enumerate(offs):
        dwell(settle, True, wait_first=True)
        end = p + direction * line_length * ld
        move(end, line_length / speed, True)
        if i + 1 < len(offs):
            move(p - lift * z0, lift_time, False)
            nxt = p + (offs[i + 1] - off) * sd
            move(nxt, max(np.linalg.norm(nxt - p) / transfer_speed, lift_time), False)
            direction = -direction
    pos_a = np.asarray(pos)
    m = pos_a.shape[0]
    return Trajectory(
        name="raster", h=h, tcp2base=_poses(np.broadcast_to(t0[:3, :3], (m, 3, 3)), pos_a),
        force_control=np.asarray(fc), wait=np.asarray(wait), q_start=np.asarray(q_start, float),
        overlay="tool", approach_speed=approach_speed,
        meta={"kind": "raster", "start_offset": list(map(float, start_offset)),
              "line_direction": ld.tolist(), "step_direction": sd.tolist(),
              "line_length": line_length, "lines": offs.tolist(), "speed": speed,
              "lift": lift, "lift_time": lift_time, "transfer_speed": transfer_speed,
              "settle": settle, "approach_speed": approach_speed},
    )


def joint_trajectory(
    robot: RobotModel,
    t: ArrayLike,
    joints: ArrayLike,
    *,
    force_control: ArrayLike | bool = False,
    wait: ArrayLike | bool = False,
    name: str = "joints",
    speed: float = 1.0,
    meta: Mapping[str, Any] | None = None,
) -> Trajectory:
    """Joint-space waypoints [rad] at times ``t`` [s], linearly interpolated at h.

    Parameters
    ----------
    t : array-like, shape (k,)
        Waypoint times [s], increasing, starting at 0.
    joints : array-like, shape (k, 6)
        [rad].
    force_control, wait : bool or array-like of bool, shape (k,)
        Per waypoint, held until the next one.
    speed : float
        Time scale factor (2: twice as fast).
    """
    from surfid.robot import forward_kinematics

    t = np.asarray(t, dtype=np.float64).reshape(-1) / speed
    j = np.asarray(joints, dtype=np.float64)
    if j.shape != (t.size, 6) or t.size < 1 or t[0] != 0 or np.any(np.diff(t) <= 0):
        raise ValueError("joint_trajectory: expected increasing times from 0 and (k, 6) joints")
    h = robot.dynamics.sample_time
    m = int(round(t[-1] / h)) + 1
    ts = np.arange(m) * h
    q = np.stack([np.interp(ts, t, j[:, i]) for i in range(6)], axis=1)
    k = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.size - 1)
    fc = np.broadcast_to(np.asarray(force_control, bool), t.shape)[k]
    wt = np.zeros(m, bool)
    w_way = np.broadcast_to(np.asarray(wait, bool), t.shape)
    first_idx = np.clip(np.round(t / h).astype(int), 0, m - 1)
    wt[first_idx[w_way]] = True
    return Trajectory(name=name, h=h, tcp2base=forward_kinematics(robot, q, "tcp"),
                      force_control=fc, wait=wt, joints=q, q_start=j[0], overlay="base",
                      meta=dict(meta or {"kind": name, "waypoints": int(t.size)}))


def cartesian_trajectory(
    robot: RobotModel,
    t: ArrayLike,
    positions: ArrayLike,
    *,
    rotvecs: ArrayLike | None = None,
    q_start: ArrayLike = THESIS_START,
    force_control: ArrayLike | bool = True,
    wait: ArrayLike | bool = False,
    speed: float = 1.0,
    overlay: Literal["base", "tool"] = "base",
    name: str = "cartesian",
) -> Trajectory:
    """TCP waypoints: positions [m] in base and rotations relative to the start.

    Parameters
    ----------
    t : array-like, shape (k,)
        [s], increasing from 0.
    positions : array-like, shape (k, 3)
        TCP positions in base [m].
    rotvecs : array-like, shape (k, 3), optional
        Rotation vectors [rad] in base axes applied to the start orientation
        (default: keep the start orientation); interpolated by slerp.
    """
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(t, dtype=np.float64).reshape(-1) / speed
    p = np.asarray(positions, dtype=np.float64)
    if p.shape != (t.size, 3) or t.size < 1 or t[0] != 0 or np.any(np.diff(t) <= 0):
        raise ValueError("cartesian_trajectory: expected increasing times from 0 "
                         "and (k, 3) positions")
    h = robot.dynamics.sample_time
    m = int(round(t[-1] / h)) + 1
    ts = np.minimum(np.arange(m) * h, t[-1])
    pos = np.stack([np.interp(ts, t, p[:, i]) for i in range(3)], axis=1)
    r0 = _start_pose(robot, q_start)[:3, :3]
    rv = (np.zeros((t.size, 3)) if rotvecs is None
          else np.asarray(rotvecs, float).reshape(t.size, 3))
    if t.size > 1:
        rot = Slerp(t, Rotation.from_rotvec(rv))(ts).as_matrix() @ r0
    else:
        rot = np.broadcast_to(Rotation.from_rotvec(rv[0]).as_matrix() @ r0, (m, 3, 3))
    k = np.clip(np.searchsorted(t, ts, side="right") - 1, 0, t.size - 1)
    fc = np.broadcast_to(np.asarray(force_control, bool), t.shape)[k]
    wt = np.zeros(m, bool)
    w_way = np.broadcast_to(np.asarray(wait, bool), t.shape)
    wt[np.clip(np.round(t / h).astype(int), 0, m - 1)[w_way]] = True
    return Trajectory(name=name, h=h, tcp2base=_poses(rot, pos), force_control=fc, wait=wt,
                      q_start=np.asarray(q_start, float), overlay=overlay,
                      meta={"kind": name, "waypoints": int(t.size)})


def default_trajectory(robot: RobotModel, scene_name: str, *, kind: str | None = None,
                       speed: float = 1.0) -> Trajectory:
    """The trajectory ``surfid simulate`` uses for a scene.

    Parameters
    ----------
    scene_name : str
        ``"plane"`` and ``"multi"`` get a raster, other scenes the thesis
        circle, unless ``kind`` says otherwise.
    kind : {"circle", "raster", "hold"}, optional
        ``hold``: search, then stay at the start pose for 60 s / speed
        (thesis 6.1: search and reorient only).
    speed : float
        Speed factor.

    Returns
    -------
    Trajectory
    """
    if not speed > 0:
        raise ValueError(f"speed: expected a positive factor, got {speed!r}")
    kind = kind or ("raster" if scene_name in ("plane", "multi") else "circle")
    if kind == "circle":
        return circle_trajectory(robot, speed=speed)
    if kind == "hold":
        return hold_trajectory(robot, duration=60.0 / speed)
    if kind != "raster":
        raise ValueError(f"kind: expected circle, raster or hold, got {kind!r}")
    if scene_name == "multi":
        # vertical lines across the groove (x = -250, -100, 50 mm) and the post
        return raster_trajectory(
            robot, start_offset=(0.0, 0.0, -0.08), line_direction=(0.0, 0.0, 1.0),
            step_direction=(1.0, 0.0, 0.0), lines=np.array([-0.25, -0.10, 0.05, 0.275, 0.35]),
            line_length=0.16, speed=0.005 * speed, lift=0.03, transfer_speed=0.03 * speed)
    # the thesis plane: vertical lines, which keep their depth on it, stepping
    # towards base +x (towards -x joint 1 turns further and the wrist, at
    # q5 of about 20 deg after the 45 deg reorientation, runs into q5 = 0)
    return raster_trajectory(
        robot, start_offset=(0.0, 0.0, -0.05), line_direction=(0.0, 0.0, 1.0),
        step_direction=(1.0, 0.0, 0.0), line_length=0.10, n_lines=3, spacing=0.04,
        speed=0.01 * speed, lift=0.01, transfer_speed=0.03 * speed)


_WAYPOINT_KINDS = {"joints_deg": 7, "tcp_mm": 4, "tcp_mm_rotvec_deg": 7}


def load_waypoints(robot: RobotModel, path: str | PathLike[str], *,
                   speed: float = 1.0) -> Trajectory:
    """Read a waypoint file (format in ``docs/simulator.md``).

    Lines starting with ``%`` or ``#`` are comments; ``% key: value`` header
    lines set ``kind`` (``joints_deg``: ``t q1..q6``; ``tcp_mm``: ``t x y z``;
    ``tcp_mm_rotvec_deg``: ``t x y z rx ry rz``), ``start_joints_deg`` (six
    numbers, for the TCP kinds), ``overlay`` (``base`` or ``tool``). Each data
    row may end with two optional 0/1 columns: force control on, wait for
    contact. Times in seconds from 0.

    Raises
    ------
    TrajectoryFileError
        Naming the file and line.
    """
    path = Path(path)
    try:
        text = path.read_text("utf-8")
    except OSError as err:
        raise TrajectoryFileError(f"{path}: cannot read the file: {err.strerror or err}") from err
    header: dict[str, str] = {}
    rows: list[list[float]] = []
    width = None
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if line[0] in "%#":
            body = line[1:].strip()
            if ":" in body:
                k, v = body.split(":", 1)
                header[k.strip().lower()] = v.strip()
            continue
        kind = header.get("kind", "joints_deg")
        if kind not in _WAYPOINT_KINDS:
            raise TrajectoryFileError(
                f"{path}:{lineno}: unknown kind {kind!r}; expected one of "
                f"{', '.join(_WAYPOINT_KINDS)}")
        try:
            vals = [float(x) for x in line.replace(",", " ").split()]
        except ValueError as err:
            raise TrajectoryFileError(
                f"{path}:{lineno}: expected numbers, got {line[:60]!r}") from err
        need = _WAYPOINT_KINDS[kind]
        if len(vals) not in (need, need + 1, need + 2):
            raise TrajectoryFileError(
                f"{path}:{lineno}: expected {need} to {need + 2} numbers for kind {kind}, "
                f"got {len(vals)}")
        if width is not None and len(vals) != width:
            raise TrajectoryFileError(f"{path}:{lineno}: expected {width} numbers like the "
                                      f"first row, got {len(vals)}")
        width = len(vals)
        rows.append(vals)
    if not rows:
        raise TrajectoryFileError(f"{path}: no waypoints found")
    a = np.asarray(rows)
    kind = header.get("kind", "joints_deg")
    need = _WAYPOINT_KINDS[kind]
    t = a[:, 0] - a[0, 0]
    if np.any(np.diff(t) <= 0):
        bad = int(np.argmax(np.diff(t) <= 0)) + 2
        raise TrajectoryFileError(f"{path}: waypoint {bad}: times must increase")
    fc = a[:, need] != 0 if a.shape[1] > need else None
    wt = a[:, need + 1] != 0 if a.shape[1] > need + 1 else False
    if kind == "joints_deg":
        return joint_trajectory(robot, t, a[:, 1:7] * DEG,
                                force_control=True if fc is None else fc,
                                wait=wt, name=path.stem, speed=speed,
                                meta={"kind": "waypoints", "file": str(path), "type": kind})
    start = THESIS_START
    if "start_joints_deg" in header:
        try:
            words = header["start_joints_deg"].replace(",", " ").split()
            start = tuple(float(x) * DEG for x in words)
        except ValueError as err:
            raise TrajectoryFileError(f"{path}: start_joints_deg: expected 6 numbers") from err
        if len(start) != 6:
            raise TrajectoryFileError(f"{path}: start_joints_deg: expected 6 numbers")
    overlay = header.get("overlay", "base")
    if overlay not in ("base", "tool"):
        raise TrajectoryFileError(f"{path}: overlay: expected base or tool, got {overlay!r}")
    rv = a[:, 4:7] * DEG if kind == "tcp_mm_rotvec_deg" else None
    traj = cartesian_trajectory(robot, t, a[:, 1:4] * MM, rotvecs=rv, q_start=start,
                                force_control=True if fc is None else fc, wait=wt,
                                speed=speed, overlay=overlay, name=path.stem)
    return Trajectory(name=traj.name, h=traj.h, tcp2base=traj.tcp2base,
                      force_control=traj.force_control, wait=traj.wait, q_start=traj.q_start,
                      overlay=traj.overlay,
                      meta={"kind": "waypoints", "file": str(path), "type": kind})


# --------------------------------------------------------------------------
# the controller


@dataclass(frozen=True, slots=True, kw_only=True)
class ControllerParams:
    """Parameters of the thesis controller (defaults: thesis section 5.5/6.2).

    Attributes
    ----------
    force_ref : float
        F_ref [N] (thesis: -4 N; negative = pushing).
    gain : float
        K [m/N]: the thesis' K = -1 works in mm per newton, i.e. -1e-3 m/N.
    integral_time : float
        Ti [s] (thesis: 0.5).
    force_filter_time : float
        Time constant of the first-order force filter [s] (thesis 5.5: 0.1
        in simulation, at least 0.25 on the real, noisy robot).
    reorient : bool
        Reorient towards zero lateral force (orientarm.m).
    reorient_window : (float, float)
        Reorient only while ``lo < -Fz < hi`` [N] (thesis: 2 and 8).
    reorient_time : float
        Time constant [s] of the reorientation: each sample turns by
        ``h / reorient_time`` of (alfa, beta). The thesis applied the whole
        angle every sample, which with joints lagging 0.1 s overshoots.
    reorient_max_rate : float
        Largest turning rate of the reorientation about each axis [rad/s]
        (the first contact with the thesis plane is 45° off; turning that at
        once would break the 50°/s joint speed limit).
    reference_filter_time : float
        Time constant of the low-pass filter on the joint references [s].
    contact_force : float
        -Fz [N] above which contact counts as established (releases a
        trajectory waiting for contact).
    wait_timeout : float
        Give up waiting for contact after this long [s] and go on (recorded).
    gravity_compensation : bool
        Compensate the payload's weight before control (thesis 3.4).
    """

    force_ref: float = -4.0
    gain: float = -1.0e-3
    integral_time: float = 0.5
    force_filter_time: float = 0.1
    reorient: bool = True
    reorient_window: tuple[float, float] = (2.0, 8.0)
    reorient_time: float = 2.0
    reorient_max_rate: float = 10.0 * DEG
    reference_filter_time: float = 0.02
    contact_force: float = 2.0
    wait_timeout: float = 60.0
    gravity_compensation: bool = True

    def __post_init__(self) -> None:
        for name in ("integral_time", "reorient_time", "wait_timeout", "reorient_max_rate"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a positive number [s]")
        for name in ("force_filter_time", "reference_filter_time"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name}: expected a non-negative number [s]")
        object.__setattr__(self, "reorient_window", tuple(float(x) for x in self.reorient_window))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready SI values."""
        return {name: getattr(self, name) if name != "reorient_window"
                else list(self.reorient_window) for name in self.__slots__}


@dataclass(frozen=True, slots=True, kw_only=True)
class LimitEvent:
    """A controller sample whose references were rejected (limitedjoints.m)."""

    t: float
    reason: str
    detail: str

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready."""
        return {"t": self.t, "reason": self.reason, "detail": self.detail}


def _mat_mul(a, b):
    """3x3 row-major tuples: a @ b."""
    return tuple(
        tuple(a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j] for j in range(3))
        for i in range(3)
    )


def _turn(a, b, v):
    """Rotate v by the smallest rotation taking unit a to unit b (Rodrigues)."""
    cx = a[1] * b[2] - a[2] * b[1]
    cy = a[2] * b[0] - a[0] * b[2]
    cz = a[0] * b[1] - a[1] * b[0]
    c = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    if c <= -1.0 + 1e-12:
        return list(v)
    # R v = v + k x v + k x (k x v) / (1 + c), k = a x b
    kv = (cy * v[2] - cz * v[1], cz * v[0] - cx * v[2], cx * v[1] - cy * v[0])
    kkv = (cy * kv[2] - cz * kv[1], cz * kv[0] - cx * kv[2], cx * kv[1] - cy * kv[0])
    f = 1.0 / (1.0 + c)
    return [v[i] + kv[i] + f * kkv[i] for i in range(3)]


def _rot_xy(alpha: float, beta: float):
    """roty(alpha) @ rotx(-beta), row-major."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    # roty(a) = [[ca,0,sa],[0,1,0],[-sa,0,ca]], rotx(-b) = [[1,0,0],[0,cb,sb],[0,-sb,cb]]
    return ((ca, -sa * sb, sa * cb), (0.0, cb, sb), (-sa, -ca * sb, ca * cb))


class ForceController:
    """The thesis controller as a stateful object stepped every h seconds.

    Parameters
    ----------
    robot : RobotModel
        Kinematics, limits, sample time, tool (for the tip estimate) and the
        payload model used for gravity compensation.
    trajectory : Trajectory
    params : ControllerParams
    arm : ScalarArm, optional
        Shared scalar kinematics.
    """

    def __init__(self, robot: RobotModel, trajectory: Trajectory,
                 params: ControllerParams | None = None, arm: ScalarArm | None = None) -> None:
        self.robot = robot
        self.traj = trajectory
        self.p = params or ControllerParams()
        self.arm = arm or ScalarArm(robot)
        h = self.h = robot.dynamics.sample_time
        if abs(trajectory.h - h) > 1e-12:
            raise ValueError(f"trajectory: sample time {trajectory.h} s, robot needs {h} s")
        q0 = [float(v) for v in trajectory.q_start]
        self.config = self.arm.config_of(robot, q0) if self.arm.ik_ok else None
        x, y, z, o = self.arm.tcp_pose(q0)
        self.rot = ((x[0], y[0], z[0]), (x[1], y[1], z[1]), (x[2], y[2], z[2]))
        self.pos = list(o)
        t0 = trajectory.tcp2base[0]
        if np.linalg.norm(t0[:3, 3] - np.asarray(o)) > 1e-6:
            raise ValueError("trajectory: its first pose is not the TCP at q_start")
        self.poses = trajectory.tcp2base[:, :3, :].tolist()
        self.force_on = trajectory.force_control.tolist()
        self.wait = trajectory.wait.tolist()
        self.joints = None if trajectory.joints is None else trajectory.joints.tolist()
        self.position_mode = self.joints is not None
        self.idx = 0
        self.done = trajectory.n <= 1
        self.wait_since: float | None = None
        # force loop state
        self.ff = [0.0, 0.0, 0.0]
        self.beta_f = (1.0 - math.exp(-h / self.p.force_filter_time)
                       if self.p.force_filter_time > 0 else 1.0)
        self.beta_q = (1.0 - math.exp(-h / self.p.reference_filter_time)
                       if self.p.reference_filter_time > 0 else 1.0)
        self.integral = 0.0
        self.u_prev = 0.0
        self.q_ik = list(q0)
        self.q_filt = list(q0)
        self.q_sent = list(q0)
        self.events: list[LimitEvent] = []
        pl = robot.payload
        self.mg = pl.mass * pl.gravity
        self.cog = tuple(float(v) for v in pl.cog)
        xs, ys, zs, _ = self.arm.sensor_pose([float(v) for v in robot.sensor.reset_joints])
        self.reset_g = self._gravity_force(xs[2], ys[2], zs[2])
        lim = robot.limits
        self.q_min = tuple(float(v) for v in lim.minimum)
        self.q_max = tuple(float(v) for v in lim.maximum)
        self.max_step = tuple(float(v) * h for v in lim.max_speed)
        self.linear = tuple((lin.name, tuple(float(c) for c in lin.coefficients),
                             lin.minimum, lin.maximum) for lin in lim.linear)
        self.names = lim.names()
        self.k_spring = robot.tool.spring_constant
        rots = trajectory.tcp2base[:, :3, :3]
        self.const_rot = bool(np.all(np.abs(rots - rots[0]) < 1e-15))
        self.in_contact = False

    def _gravity_force(self, rz0: float, rz1: float, rz2: float):
        """Payload weight in S from the third row of R_S (base z in S axes)."""
        return (-self.mg * rz0, -self.mg * rz1, -self.mg * rz2)

    def _check(self, q, t: float):
        """limitedjoints.m: None if acceptable, else (reason, detail)."""
        names = self.names
        for i in range(6):
            if not (self.q_min[i] < q[i] < self.q_max[i]):
                return "position", f"{names[i]} = {math.degrees(q[i]):.2f} deg"
            if abs(q[i] - self.q_sent[i]) >= self.max_step[i]:
                rate = math.degrees(q[i] - self.q_sent[i]) / self.h
                return "speed", f"{names[i]} at {rate:.1f} deg/s"
        for name, coef, lo, hi in self.linear:
            v = sum(c * qi for c, qi in zip(coef, q, strict=True))
            if not (lo < v < hi):
                return "position", f"{name} = {math.degrees(v):.2f} deg"
        return None

    def step(self, t: float, wrench, sensor_rot_row3) -> list[float]:
        """One controller sample.

        Parameters
        ----------
        t : float
            Time [s].
        wrench : sequence of 6 floats
            Sensor reading in S [N, N·m], zeroed at the reset pose.
        sensor_rot_row3 : 3 floats
            Third row of the measured R_S (base z expressed in S), for the
            gravity compensation.

        Returns
        -------
        list of 6 floats
            Joint references sent to the robot [rad].
        """
        p = self.p
        fx, fy, fz = wrench[0], wrench[1], wrench[2]
        if p.gravity_compensation:
            g = self._gravity_force(*sensor_rot_row3)
            fx += self.reset_g[0] - g[0]
            fy += self.reset_g[1] - g[1]
            fz += self.reset_g[2] - g[2]
        ff = self.ff
        b = self.beta_f
        ff[0] += b * (fx - ff[0])
        ff[1] += b * (fy - ff[1])
        ff[2] += b * (fz - ff[2])
        fzf = ff[2]
        self.in_contact = -fzf > p.contact_force
        # trajectory index
        prev = self.idx
        if not self.done:
            if self.wait[prev] and not self.in_contact:
                if self.wait_since is None:
                    self.wait_since = t
                if t - self.wait_since >= p.wait_timeout:
                    self.events.append(LimitEvent(t=t, reason="timeout",
                                                  detail="no contact; trajectory resumed"))
                    self.wait_since = None
                    self.idx = prev + 1
            else:
                self.wait_since = None
                self.idx = prev + 1
            if self.idx >= len(self.poses) - 1:
                self.idx = len(self.poses) - 1
                self.done = True
        k = self.idx
        force_on = self.force_on[k]
        # force PI along the tool axis and reorientation, in the tool frame
        du = 0.0
        rot_o = None
        guarded = (force_on and self.traj.approach_speed > 0 and not self.done
                   and self.wait[k] and not self.in_contact)
        if guarded:
            du = self.traj.approach_speed * self.h
            self.integral += du
            self.u_prev += du
            self.position_mode = False
        elif force_on:
            e = p.force_ref - fzf
            vark = p.gain * (-math.atan(fzf) / math.pi + 0.5)
            self.integral += vark * e * self.h / p.integral_time
            u = vark * e + self.integral
            du = u - self.u_prev
            self.u_prev = u
            lo, hi = p.reorient_window
            if p.reorient and lo < -fzf < hi:
                gain = self.h / p.reorient_time
                cap = p.reorient_max_rate * self.h
                alfa = min(max(gain * math.atan(ff[0] / fzf), -cap), cap)
                beta = min(max(gain * math.atan(ff[1] / fzf), -cap), cap)
                rot_o = _rot_xy(alfa, beta)
            self.position_mode = False
        # feed-forward: trajectory increment prev -> k
        rot, pos = self.rot, self.pos
        if k != prev:
            a, bpose = self.poses[prev], self.poses[k]
            dp = [bpose[i][3] - a[i][3] for i in range(3)]
            if self.traj.overlay == "tool":
                # turn the increment with the smallest rotation taking the
                # trajectory's tool axis to the commanded one (no spin)
                dp = _turn((a[0][2], a[1][2], a[2][2]), (rot[0][2], rot[1][2], rot[2][2]), dp)
            if not self.const_rot:
                rat = ((a[0][0], a[1][0], a[2][0]), (a[0][1], a[1][1], a[2][1]),
                       (a[0][2], a[1][2], a[2][2]))
                rb = tuple(tuple(bpose[i][:3]) for i in range(3))
                rot = _mat_mul(_mat_mul(rb, rat), rot)
            pos = [pos[0] + dp[0], pos[1] + dp[1], pos[2] + dp[2]]
        if du != 0.0 or rot_o is not None:
            zc = (rot[0][2], rot[1][2], rot[2][2])
            if rot_o is not None:
                # rotate about the estimated tip (0, 0, -c) in the tool frame
                c_est = max(-fzf, 0.0) / self.k_spring
                rot_new = _mat_mul(rot, rot_o)
                zn = (rot_new[0][2], rot_new[1][2], rot_new[2][2])
                pos = [pos[i] - c_est * zc[i] + c_est * zn[i] for i in range(3)]
                rot = rot_new
                zc = zn
            pos = [pos[i] + du * zc[i] for i in range(3)]
        self.rot, self.pos = rot, pos
        # joints: passthrough in pure position mode, else IK seeded with the last solution
        if self.position_mode:
            q_new = self.joints[k]
        else:
            q_new = None
            if self.config is not None:
                q_new = self.arm.ik_tcp((rot[0][0], rot[1][0], rot[2][0]),
                                        (rot[0][1], rot[1][1], rot[2][1]),
                                        (rot[0][2], rot[1][2], rot[2][2]), pos,
                                        self.q_ik, self.config)
            if q_new is None:
                self.events.append(LimitEvent(t=t, reason="unreachable",
                                              detail="IK has no solution; references held"))
                q_new = self.q_ik
        self.q_ik = list(q_new)
        bq = self.beta_q
        qf = self.q_filt
        for i in range(6):
            qf[i] += bq * (q_new[i] - qf[i])
        bad = self._check(qf, t)
        if bad is None:
            self.q_sent = list(qf)
        else:
            self.events.append(LimitEvent(t=t, reason=bad[0], detail=bad[1]))
        return self.q_sent


__all__ = [
    "THESIS_START",
    "ControllerParams",
    "ForceController",
    "LimitEvent",
    "ScalarArm",
    "Trajectory",
    "TrajectoryFileError",
    "cartesian_trajectory",
    "circle_trajectory",
    "default_trajectory",
    "hold_trajectory",
    "joint_trajectory",
    "load_waypoints",
    "raster_trajectory",
]
