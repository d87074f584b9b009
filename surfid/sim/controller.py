"""The thesis' force controller at 5 ms and its scalar kinematics.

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
from dataclasses import dataclass
from typing import Any

import numpy as np

from surfid.robot.model import RobotModel
from surfid.sim.arm import ScalarArm
from surfid.sim.trajectory import Trajectory
from surfid.units import DEG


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
    "ControllerParams",
    "ForceController",
    "LimitEvent",
    "ScalarArm",
]
