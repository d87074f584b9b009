"""Analytic inverse kinematics for 6-joint arms with a spherical wrist.

Supported structure (checked by :func:`check_ik_structure`): standard DH with
``|alpha_1| = |alpha_3| = |alpha_4| = |alpha_5| = 90 deg``, ``alpha_2 = 0``
(parallel shoulder and elbow axes), and ``a_4 = a_5 = d_5 = 0`` (the last three
axes meet in the wrist centre). The IRB-2000 has this structure (thesis 3.2).

The position problem gives the first three DH angles (two shoulder and two
elbow choices), the orientation problem the last three (two wrist choices):
eight configurations in all, each labelled by a :class:`Config`.

Batch calls never raise for a single pose: they return all solutions with
``reachable`` and ``within_limits`` masks. :func:`solve_ik` is the single-pose
helper that raises :class:`~surfid.errors.UnreachablePoseError` or
:class:`~surfid.errors.JointLimitError` naming the pose and the joint.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_joints, as_transforms
from surfid.errors import JointLimitError, SurfidError, UnreachablePoseError
from surfid.robot.kinematics import Frame, _chain, forward_kinematics, frame2flange
from surfid.robot.model import RobotModel

_TOL = 1e-9


@dataclass(frozen=True, slots=True)
class Config:
    """One of the eight arm configurations.

    Attributes
    ----------
    shoulder : int
        +1: the arm reaches towards the wrist centre ("front"); -1: over the
        back, with joint 1 turned by about 180 deg ("back").
    elbow : int
        +1: elbow "up", -1: elbow "down" (see ``docs/conventions.md``).
    wrist : int
        +1: ``sin(theta_5) >= 0`` ("noflip"), -1: flipped wrist.
    """

    shoulder: int
    elbow: int
    wrist: int

    def label(self) -> str:
        """Human-readable label, e.g. ``"front/up/noflip"``."""
        return "/".join(
            [
                "front" if self.shoulder > 0 else "back",
                "up" if self.elbow > 0 else "down",
                "noflip" if self.wrist > 0 else "flip",
            ]
        )

    @classmethod
    def parse(cls, text: str) -> Config:
        """Parse ``"front/up/noflip"`` (any order of the three words)."""
        words = {w.strip().lower() for w in text.replace(",", "/").split("/") if w.strip()}
        table = {
            "front": ("shoulder", 1), "back": ("shoulder", -1),
            "up": ("elbow", 1), "down": ("elbow", -1),
            "noflip": ("wrist", 1), "flip": ("wrist", -1),
        }
        vals = {}
        for w in words:
            if w not in table:
                raise ValueError(
                    f"config: unknown word {w!r}; expected front|back, up|down, noflip|flip"
                )
            k, v = table[w]
            if k in vals:
                raise ValueError(f"config: {k} given twice in {text!r}")
            vals[k] = v
        missing = {"shoulder", "elbow", "wrist"} - set(vals)
        if missing:
            raise ValueError(f"config: {text!r} does not say {', '.join(sorted(missing))}")
        return cls(**vals)


CONFIGS: tuple[Config, ...] = tuple(
    Config(s, e, w) for s, e, w in itertools.product((1, -1), (1, -1), (1, -1))
)


@dataclass(frozen=True, slots=True, kw_only=True)
class IKResult:
    """All inverse-kinematics solutions for a batch of poses.

    Attributes
    ----------
    q : ndarray, shape (..., 8, 6)
        Joint angles [rad] per configuration (in the order of :data:`CONFIGS`);
        NaN where unreachable.
    reachable : ndarray of bool, shape (..., 8)
        The solution reproduces the pose (FK residual below 1e-6 m / rad).
    within_limits : ndarray of bool, shape (..., 8)
        The solution satisfies every joint and linear limit.
    configs : tuple of Config
    """

    q: NDArray[np.float64]
    reachable: NDArray[np.bool_]
    within_limits: NDArray[np.bool_]
    configs: tuple[Config, ...] = CONFIGS

    def select(
        self,
        *,
        seed: ArrayLike | None = None,
        config: Config | None = None,
        require_limits: bool = True,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_]]:
        """One solution per pose.

        Parameters
        ----------
        seed : array-like, shape (..., 6) or (6,), optional
            Choose the valid solution nearest to this configuration [rad].
        config : Config, optional
            Choose this configuration.
        require_limits : bool
            With ``seed``, prefer solutions within the limits.

        Returns
        -------
        q : ndarray, shape (..., 6)
            NaN where no acceptable solution exists.
        reachable, within_limits : ndarray of bool, shape (...)
        """
        if config is not None:
            k = self.configs.index(config)
            return self.q[..., k, :], self.reachable[..., k], self.within_limits[..., k]
        if seed is None:
            raise ValueError("select: give a seed or a config")
        seed = as_joints(seed, "seed")
        dist = np.linalg.norm(np.nan_to_num(self.q - seed[..., None, :], nan=1e9), axis=-1)
        dist = np.where(self.reachable, dist, np.inf)
        if require_limits:
            dist = dist + np.where(self.within_limits, 0.0, 1e6)
        k = np.argmin(dist, axis=-1)
        take = np.take_along_axis
        q = take(self.q, k[..., None, None], axis=-2)[..., 0, :]
        ok = take(self.reachable, k[..., None], axis=-1)[..., 0]
        lim = take(self.within_limits, k[..., None], axis=-1)[..., 0]
        return q, ok, lim


def check_ik_structure(robot: RobotModel) -> None:
    """Raise :class:`SurfidError` if the arm is not of the supported structure."""
    dh = robot.dh
    s = np.abs(np.sin(dh.alpha))
    problems = []
    for i in (0, 2, 3, 4):
        if abs(s[i] - 1) > 1e-9:
            problems.append(f"|alpha_{i + 1}| must be 90 deg")
    if abs(np.sin(dh.alpha[1])) > 1e-9 or np.cos(dh.alpha[1]) < 0:
        problems.append("alpha_2 must be 0")
    for name, val in (("a_4", dh.a[3]), ("a_5", dh.a[4]), ("d_5", dh.d[4])):
        if abs(val) > 1e-12:
            problems.append(f"{name} must be 0")
    if dh.a[1] <= 0:
        problems.append("a_2 must be positive")
    if problems:
        raise SurfidError(
            f"robot {robot.name!r}: analytic IK needs a spherical wrist: " + "; ".join(problems)
        )


def _wrap_near(q: NDArray[np.float64], ref: NDArray[np.float64]) -> NDArray[np.float64]:
    return q - 2 * np.pi * np.round((q - ref) / (2 * np.pi))


def inverse_kinematics(
    robot: RobotModel,
    target2base: ArrayLike,
    frame: Frame = "flange",
    compression: ArrayLike = 0.0,
    seed: ArrayLike | None = None,
) -> IKResult:
    """All analytic IK solutions for poses of ``frame``.

    Parameters
    ----------
    robot : RobotModel
    target2base : array-like, shape (..., 4, 4)
        Desired pose of ``frame`` in the base frame [m].
    frame : {"flange", "sensor", "tcp"}
    compression : array-like, shape (...), optional
        Spring compression [m] for ``frame="tcp"``.
    seed : array-like, shape (..., 6) or (6,), optional
        Joint angles [rad]; each solution's revolute joints are shifted by
        multiples of 2 pi to lie nearest to it (otherwise into (-pi, pi]).

    Returns
    -------
    IKResult

    Examples
    --------
    >>> from surfid.robot import load_robot, forward_kinematics
    >>> robot = load_robot("irb2000")
    >>> q0 = np.radians([10, 20, -5, 30, 60, -40])
    >>> res = inverse_kinematics(robot, forward_kinematics(robot, q0))
    >>> q, ok, lim = res.select(seed=q0)
    >>> bool(ok), bool(np.allclose(q, q0))
    (True, True)
    """
    check_ik_structure(robot)
    target = as_transforms(target2base, "target2base")
    f2b = target @ np.linalg.inv(frame2flange(robot, frame, compression))
    dh = robot.dh
    shape = f2b.shape[:-2]
    r06 = f2b[..., :3, :3]
    p06 = f2b[..., :3, 3]
    # wrist centre: p_flange - R06 Rx(-alpha6) (a6, 0, d6)
    ca6, sa6 = np.cos(dh.alpha[5]), np.sin(dh.alpha[5])
    v6 = np.array([dh.a[5], sa6 * dh.d[5], ca6 * dh.d[5]])
    pw = p06 - r06 @ v6
    x, y, z = pw[..., 0], pw[..., 1], pw[..., 2]

    sa1 = np.sign(np.sin(dh.alpha[0]))
    sa3 = np.sign(np.sin(dh.alpha[2]))
    off = dh.d[1] + dh.d[2]
    s_req = -off * sa1
    r = np.hypot(x, y)
    phi0 = np.arctan2(y, x)
    ratio = np.clip(s_req / np.where(r > 0, r, 1.0), -1.0, 1.0)
    ok_r = r >= abs(s_req) - _TOL
    asn = np.arcsin(ratio)
    theta1 = {1: phi0 - asn, -1: phi0 - np.pi + asn}

    a2 = dh.a[1]
    l3x, l3y = dh.a[2], -sa3 * dh.d[3]
    l3 = np.hypot(l3x, l3y)
    phi = np.arctan2(l3y, l3x)

    q_all = np.full((*shape, 8, 6), np.nan)
    for k, cfg in enumerate(CONFIGS):
        t1 = theta1[cfg.shoulder]
        c1, s1 = np.cos(t1), np.sin(t1)
        big_x = c1 * x + s1 * y - dh.a[0]
        big_y = sa1 * (z - dh.d[0])
        dd = (big_x**2 + big_y**2 - a2**2 - l3**2) / (2 * a2 * l3)
        ok = ok_r & (np.abs(dd) <= 1 + 1e-12)
        gamma = cfg.elbow * np.arccos(np.clip(dd, -1, 1))
        t2 = np.arctan2(big_y, big_x) - np.arctan2(l3 * np.sin(gamma), a2 + l3 * np.cos(gamma))
        t3 = gamma - phi
        th = np.zeros((*shape, 6))
        th[..., 0], th[..., 1], th[..., 2] = t1, t2, t3
        r03, _ = _chain(robot, th, upto=3)
        r36 = np.swapaxes(r03, -1, -2) @ r06
        zc = r36[..., :, 2]
        s4 = np.sign(np.sin(dh.alpha[3]))
        s5 = np.sign(np.sin(dh.alpha[4]))
        c5 = -s4 * s5 * zc[..., 2]
        sn5 = cfg.wrist * np.hypot(zc[..., 0], zc[..., 1])
        t5 = np.arctan2(sn5, c5)
        w = cfg.wrist * s5
        singular = np.abs(sn5) < 1e-9
        t4 = np.where(singular, 0.0, np.arctan2(w * zc[..., 1], w * zc[..., 0]))
        th[..., 3], th[..., 4] = t4, t5
        r05, _ = _chain(robot, th, upto=5)
        rx6t = np.array([[1, 0, 0], [0, ca6, sa6], [0, -sa6, ca6]])
        r56 = np.swapaxes(r05, -1, -2) @ r06 @ rx6t
        th[..., 5] = np.arctan2(r56[..., 1, 0], r56[..., 0, 0])
        # DH thetas include the offsets: convert to joint angles
        q = robot.dh.joints_from_thetas(th)
        q = np.where(ok[..., None], q, np.nan)
        q_all[..., k, :] = q

    ref = np.zeros(6) if seed is None else as_joints(seed, "seed")[..., None, :]
    q_all = _wrap_near(q_all, ref)
    # verify against forward kinematics (catches degenerate geometry)
    fk = forward_kinematics(robot, np.nan_to_num(q_all))
    pos_err = np.linalg.norm(fk[..., :3, 3] - f2b[..., None, :3, 3], axis=-1)
    rot_err = np.linalg.norm(fk[..., :3, :3] - f2b[..., None, :3, :3], axis=(-2, -1))
    reachable = np.isfinite(q_all).all(axis=-1) & (pos_err < 1e-6) & (rot_err < 1e-6)
    q_all = np.where(reachable[..., None], q_all, np.nan)
    within = reachable & robot.limits.within(np.nan_to_num(q_all))
    return IKResult(q=q_all, reachable=reachable, within_limits=within)


def solve_ik(
    robot: RobotModel,
    target2base: ArrayLike,
    frame: Frame = "flange",
    *,
    compression: float = 0.0,
    seed: ArrayLike | None = None,
    config: Config | None = None,
) -> NDArray[np.float64]:
    """One IK solution for one pose, raising if there is none.

    Parameters
    ----------
    target2base : array-like, shape (4, 4)
    seed : array-like, shape (6,), optional
        Pick the solution within the limits nearest to it [rad]
        (default: the zero configuration).
    config : Config, optional
        Pick this configuration instead.

    Returns
    -------
    q : ndarray, shape (6,)
        Joint angles [rad].

    Raises
    ------
    UnreachablePoseError
        No configuration reaches the pose (or not the requested one).
    JointLimitError
        The chosen solution violates a limit; the message names the joint.
    """
    target = as_transforms(target2base, "target2base")
    if target.shape != (4, 4):
        raise ValueError(f"target2base: expected shape (4, 4), got {target.shape}")
    seed_arr = np.zeros(6) if seed is None else as_joints(seed, "seed")
    res = inverse_kinematics(robot, target, frame, compression, seed=seed_arr)
    where = "position ({:.1f}, {:.1f}, {:.1f}) mm".format(*tuple(target[:3, 3] * 1000))
    if config is not None:
        q, ok, lim = res.select(config=config)
        if not ok:
            raise UnreachablePoseError(
                f"pose at {where} is not reachable in configuration {config.label()}"
            )
    else:
        if not res.reachable.any():
            raise UnreachablePoseError(f"pose at {where} is outside the workspace of {robot.name}")
        q, ok, lim = res.select(seed=seed_arr)
    if not lim:
        viol = robot.limits.violations(q)
        names = [n for n, v in zip(robot.limits.names(), viol, strict=True) if v]
        raise JointLimitError(
            f"pose at {where}: solution {np.round(np.degrees(q), 2).tolist()} deg "
            f"violates the limit on {', '.join(names)}"
        )
    return q
