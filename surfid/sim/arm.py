"""Scalar kinematics of one pose for the simulated controller's 5 ms loop.

The analytic FK/IK of :mod:`surfid.robot` are vectorised and cost 0.1–1 ms for
one pose; :class:`ScalarArm` is a pure-Python single-pose path (same
formulas, tested against them) that the 16 000-step loop of
:mod:`surfid.sim.controller` can afford. Importable from there too.
"""

from __future__ import annotations

import math

import numpy as np

from surfid.errors import SurfidError, UnreachablePoseError
from surfid.robot.model import RobotModel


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
    >>> from surfid.sim.trajectory import THESIS_START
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
