"""Feed-forward trajectories for the simulated force controller.

The thesis' circle (section 6.2, with optional lift-offs: touch and go), raster
lines with lift-off and re-approach, holding still, joint- and Cartesian-space
waypoints and waypoint files (format in ``docs/simulator.md``). Each is a
:class:`Trajectory`: one entry per controller sample, with the force-control
and wait-for-contact flags :class:`surfid.sim.controller.ForceController` reads.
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

from surfid.errors import SurfidError
from surfid.robot.model import RobotModel
from surfid.units import DEG, MM

THESIS_START = (0.0, 0.0, 0.0, math.pi / 2, math.pi / 2, 0.0)
"""The thesis' start pose q = (0, 0, 0, 90°, 90°, 0) [rad]."""


class TrajectoryFileError(SurfidError, ValueError):
    """A waypoint file is invalid; the message names the file and line."""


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
                    duration: float = 10.0, approach_speed: float = 0.0,
                    final_pause: float = 0.0, lift: float = 0.030,
                    lift_time: float = 1.0) -> Trajectory:
    """Stay at the start pose with force control on (thesis 6.1: search and reorient).

    Parameters
    ----------
    duration : float
        [s] after contact (the trajectory waits for contact first).
    approach_speed : float
        Guarded approach speed [m/s] (0: the thesis' PI search).
    final_pause : float
        If positive: at the end, switch force control off, lift off by
        ``lift`` [m] along the (reoriented) tool axis in ``lift_time`` [s]
        and stay this long [s] in free air, so the sensor offset is measured
        after the contact too. 0: end in contact (the thesis).
    """
    h = robot.dynamics.sample_time
    m = int(round(duration / h)) + 1
    t0 = _start_pose(robot, q_start)
    pos = np.broadcast_to(t0[:3, 3], (m, 3))
    force = np.ones(m, bool)
    if final_pause > 0:
        if not (lift > 0 and lift_time > 0):
            raise ValueError("hold: lift and lift_time must be positive")
        n_up, n_pause = max(1, int(round(lift_time / h))), int(round(final_pause / h))
        up = t0[:3, 3] - lift * _smooth(n_up)[:, None] * t0[:3, 2]
        pos = np.concatenate([pos, up, np.broadcast_to(up[-1], (n_pause, 3))])
        force = np.concatenate([force, np.zeros(n_up + n_pause, bool)])
    wait = np.zeros(pos.shape[0], bool)
    wait[0] = True
    meta = {"kind": "hold", "duration": duration, "approach_speed": approach_speed}
    if final_pause > 0:
        meta.update(final_pause=final_pause, lift=lift, lift_time=lift_time)
    return Trajectory(name="hold", h=h,
                      tcp2base=_poses(np.broadcast_to(t0[:3, :3], (pos.shape[0], 3, 3)), pos),
                      force_control=force, wait=wait, q_start=np.asarray(q_start, float),
                      approach_speed=approach_speed,
                      # a constant pose has no increments to turn; the lift-off follows
                      # the reoriented tool
                      overlay="tool" if final_pause > 0 else "base", meta=meta)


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
    lift_every: float | None = None,
    lift: float = 0.030,
    lift_time: float = 1.0,
    pause: float = 1.0,
    settle: float = 0.5,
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
        With ``wait_for_contact`` or ``lift_every``: guarded approach speed
        [m/s] (0: the thesis' PI search, about 4 mm/s).
    lift_every : float, optional
        Touch and go: after every ``lift_every`` seconds of circle, pause the
        circle, switch force control off, lift off by ``lift`` along the start
        tool axis in ``lift_time``, stay in free air for ``pause`` seconds,
        come back down in ``lift_time`` (waiting for contact, with a guarded
        approach if it is not met), settle for ``settle`` seconds and go on
        along the circle; the session ends with a last lift-off and pause.
        The free-air pauses let the sensor offset be measured during a long
        session (its slow drift is not observable in contact). None: no
        lift-off (the thesis).
    lift, lift_time, pause, settle : float
        [m], [s], [s], [s]; see ``lift_every``. ``lift`` should exceed the
        spring compression (11.4 mm at 4 N) with a margin, or the pen never
        leaves the surface.

    Returns
    -------
    Trajectory
    """
    if not (radius > 0 and period > 0 and speed > 0 and turns > 0):
        raise ValueError("circle: radius, period, speed and turns must be positive")
    if lift_every is not None and not (lift_every > 0 and lift > 0 and lift_time > 0
                                       and pause >= 0 and settle >= 0):
        raise ValueError("circle: lift_every, lift and lift_time must be positive, "
                         "pause and settle non-negative")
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
    force = np.ones(m, bool)
    wait = np.zeros(m, bool)
    wait[0] = wait_for_contact
    if lift_every is not None:
        pos, force, wait = _touch_and_go(pos, wait, h, lift_every, -lift * z0, lift_time,
                                         pause, settle)
    rot = np.broadcast_to(t0[:3, :3], (pos.shape[0], 3, 3))
    meta = {"kind": "circle", "radius": radius, "period": period, "speed": speed,
            "turns": turns, "center": center.tolist(), "wait_for_contact": wait_for_contact,
            "approach_speed": approach_speed}
    if lift_every is not None:
        meta.update(lift_every=lift_every, lift=lift, lift_time=lift_time, pause=pause,
                    settle=settle)
    return Trajectory(
        name="circle", h=h, tcp2base=_poses(rot, pos), force_control=force,
        wait=wait, q_start=np.asarray(q_start, float), overlay="base",
        approach_speed=approach_speed, meta=meta,
    )


def spiral_trajectory(
    robot: RobotModel,
    *,
    radius: float = 0.040,
    turns: float = 3.0,
    speed: float = 0.010,
    q_start: ArrayLike = THESIS_START,
    approach_speed: float = 0.020,
    lift_every: float | None = 10.0,
    lift: float = 0.030,
    lift_time: float = 1.0,
    pause: float = 1.0,
    settle: float = 0.5,
) -> Trajectory:
    """An Archimedean spiral from the start TCP out to ``radius``: a small cap.

    The spiral lies in the plane perpendicular to the tool axis at the start
    pose, centred on the start TCP, ``r = radius * phi / (2 pi turns)``, and
    is run at a constant path speed. On a sphere whose pole faces the tool it
    covers a cap of half-angle ``asin(radius / R)`` (9.2 degrees for 40 mm on
    R = 250 mm), on a cylinder an arc of ``2 radius / R`` of its circumference:
    the small-cap sessions of ``benchmarks/bench_smallcap.py``, where the
    points alone fix the radius poorly and the force normals decide. The
    orientation stays that of the start pose (the reorientation turns the
    tool); the trajectory waits for contact at its start (guarded approach),
    and lifts off every ``lift_every`` seconds of path into free air as
    :func:`circle_trajectory`'s touch and go, ending lifted.

    Parameters
    ----------
    radius : float
        Outer radius of the spiral [m].
    turns : float
        Number of turns (the spacing between turns is ``radius / turns``).
    speed : float
        Path speed [m/s].
    q_start : array-like, shape (6,)
        [rad].
    approach_speed : float
        Guarded approach speed [m/s] to the first and every later contact.
    lift_every : float or None
        Seconds of path between lift-offs (None: one contact, ending in
        contact).
    lift, lift_time, pause, settle : float
        [m], [s], [s], [s]; as :func:`circle_trajectory`.

    Returns
    -------
    Trajectory

    Examples
    --------
    >>> from surfid.robot import load_robot
    >>> tr = spiral_trajectory(load_robot("irb2000"), lift_every=None)
    >>> p = tr.tcp2base[:, :3, 3] - tr.tcp2base[0, :3, 3]
    >>> round(float(np.linalg.norm(p[-1])) * 1e3, 3), round(tr.duration, 1)
    (40.0, 38.1)
    """
    if not (radius > 0 and turns > 0 and speed > 0):
        raise ValueError("spiral: radius, turns and speed must be positive")
    if lift_every is not None and not (lift_every > 0 and lift > 0 and lift_time > 0
                                       and pause >= 0 and settle >= 0):
        raise ValueError("spiral: lift_every, lift and lift_time must be positive, "
                         "pause and settle non-negative")
    h = robot.dynamics.sample_time
    t0 = _start_pose(robot, q_start)
    z0 = t0[:3, 2]
    u = t0[:3, 0] - (t0[:3, 0] @ z0) * z0
    u /= np.linalg.norm(u)
    e = np.cross(z0, u)
    phi_max = 2.0 * np.pi * turns
    a = radius / phi_max
    # arc length of r = a phi from 0 to phi, tabulated and inverted
    phi = np.linspace(0.0, phi_max, 20001)
    arc = 0.5 * a * (phi * np.sqrt(1.0 + phi**2) + np.arcsinh(phi))
    m = int(round(arc[-1] / speed / h)) + 1
    ph = np.interp(np.linspace(0.0, arc[-1], m), arc, phi)
    r = a * ph
    pos = t0[:3, 3] + r[:, None] * (np.cos(ph)[:, None] * u + np.sin(ph)[:, None] * e)
    force = np.ones(m, bool)
    wait = np.zeros(m, bool)
    wait[0] = True
    if lift_every is not None:
        pos, force, wait = _touch_and_go(pos, wait, h, lift_every, -lift * z0, lift_time,
                                         pause, settle)
    rot = np.broadcast_to(t0[:3, :3], (pos.shape[0], 3, 3))
    meta = {"kind": "spiral", "radius": radius, "turns": turns, "speed": speed,
            "center": t0[:3, 3].tolist(), "approach_speed": approach_speed}
    if lift_every is not None:
        meta.update(lift_every=lift_every, lift=lift, lift_time=lift_time, pause=pause,
                    settle=settle)
    return Trajectory(
        name="spiral", h=h, tcp2base=_poses(rot, pos), force_control=force,
        wait=wait, q_start=np.asarray(q_start, float), overlay="base",
        approach_speed=approach_speed, meta=meta,
    )


def _touch_and_go(pos, wait, h: float, every: float, up, lift_time: float, pause: float,
                  settle: float):
    """Insert lift-offs into a path sampled at ``h``: every ``every`` seconds
    of path, rise by ``up`` (m, base axes; force control off, the PI state
    frozen) in ``lift_time``, stay ``pause`` s, come back down the same way
    (so no offset accumulates between the base-axes lift and the reoriented
    tool), then wait for contact (a guarded approach if the surface is no
    longer where it was) and dwell ``settle`` s under force control before
    the path goes on."""
    k = max(1, int(round(every / h)))
    n_up, n_pause, n_settle = (max(1, int(round(lift_time / h))), int(round(pause / h)),
                               max(1, int(round(settle / h))))
    rise = _smooth(n_up)[:, None] * np.asarray(up, float)
    parts_p, parts_f, parts_w = [], [], []
    offset = np.zeros(3)
    m = pos.shape[0]
    for a in range(0, m, k):
        b = min(m, a + k)
        if m - b <= 1:  # the path's last sample belongs to the last stretch
            b = m
        parts_p.append(pos[a:b] + offset)
        parts_f.append(np.ones(b - a, bool))
        parts_w.append(wait[a:b])
        last = pos[b - 1]
        if b >= m:  # end in free air too
            parts_p.append(last + rise)
            parts_p.append(np.broadcast_to(last + rise[-1], (n_pause, 3)))
            parts_f.append(np.zeros(n_up + n_pause, bool))
            parts_w.append(np.zeros(n_up + n_pause, bool))
            break
        parts_p.append(last + rise)
        parts_p.append(np.broadcast_to(last + rise[-1], (n_pause, 3)))
        parts_p.append(last + rise[::-1][1:])
        parts_p.append(np.broadcast_to(last, (n_settle + 1, 3)))
        parts_f.append(np.zeros(2 * n_up + n_pause - 1, bool))
        parts_f.append(np.ones(n_settle + 1, bool))
        w = np.zeros(2 * n_up + n_pause + n_settle, bool)
        w[2 * n_up + n_pause - 1] = True
        parts_w.append(w)
    return np.concatenate(parts_p), np.concatenate(parts_f), np.concatenate(parts_w)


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
    line_length: float | ArrayLike = 0.10,
    lines: ArrayLike | None = None,
    line_directions: ArrayLike | None = None,
    n_lines: int = 3,
    spacing: float = 0.04,
    speed: float = 0.010,
    lift: float = 0.030,
    lift_time: float = 1.0,
    transfer_speed: float = 0.030,
    settle: float = 1.0,
    approach_speed: float = 0.020,
    final_pause: float = 1.0,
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
    line_length : float or array-like of float
        [m]; one for all lines or one per line.
    lines : array-like of float, optional
        Offsets of the lines along ``step_direction`` [m]; default
        ``spacing * arange(n_lines)``.
    line_directions : array-like, shape (k, 3), optional
        One sweep direction per line (base axes), each line starting where
        the transfer ends (the end of the previous line, moved by the step):
        e.g. a line down one object, then one across another. Default: the
        serpentine, ``line_direction`` and its reverse in turn.
    speed, transfer_speed : float
        Sweep and transfer speed [m/s].
    lift : float
        Lift-off distance [m]; more than the spring compression (11.4 mm at
        4 N), or the pen stays on the surface and the pause is no free air.
    lift_time, settle : float
        Duration of the lift-off and of the dwell after contact [s].
    approach_speed : float
        Speed of the guarded approach to each line [m/s] (0: the thesis' PI
        search, about 4 mm/s).
    final_pause : float
        After the last line, lift off and stay this long in free air [s], so
        the sensor offset is measured after the last contact too (0: end in
        contact).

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
    try:
        lengths = np.broadcast_to(np.asarray(line_length, dtype=np.float64), offs.shape)
    except ValueError:
        raise ValueError(f"line_length: expected one length or one per line ({offs.size}), "
                         f"got {np.shape(line_length)}") from None
    if offs.size < 1 or not (np.all(lengths > 0) and speed > 0 and transfer_speed > 0):
        raise ValueError("raster: need at least one line and positive lengths and speeds")
    if line_directions is None:
        dirs = [ld * (1.0 if i % 2 == 0 else -1.0) for i in range(offs.size)]
    else:
        ldirs = np.asarray(line_directions, dtype=np.float64)
        if ldirs.shape != (offs.size, 3):
            raise ValueError(f"line_directions: expected shape ({offs.size}, 3), one per line, "
                             f"got {ldirs.shape}")
        dirs = [tangent(v, f"line_directions[{i}]") for i, v in enumerate(ldirs)]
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
    for i, off in enumerate(offs):
        dwell(settle, True, wait_first=True)
        end = p + lengths[i] * dirs[i]
        move(end, lengths[i] / speed, True)
        if i + 1 < len(offs):
            move(p - lift * z0, lift_time, False)
            nxt = p + (offs[i + 1] - off) * sd
            move(nxt, max(np.linalg.norm(nxt - p) / transfer_speed, lift_time), False)
        elif final_pause > 0:
            move(p - lift * z0, lift_time, False)
            dwell(final_pause, False)
    pos_a = np.asarray(pos)
    m = pos_a.shape[0]
    return Trajectory(
        name="raster", h=h, tcp2base=_poses(np.broadcast_to(t0[:3, :3], (m, 3, 3)), pos_a),
        force_control=np.asarray(fc), wait=np.asarray(wait), q_start=np.asarray(q_start, float),
        overlay="tool", approach_speed=approach_speed,
        meta={"kind": "raster", "start_offset": list(map(float, start_offset)),
              "line_direction": ld.tolist(), "step_direction": sd.tolist(),
              "line_directions": [d.tolist() for d in dirs],
              "line_length": (float(lengths[0]) if np.ndim(line_length) == 0
                              else lengths.tolist()),
              "lines": offs.tolist(), "speed": speed,
              "lift": lift, "lift_time": lift_time, "transfer_speed": transfer_speed,
              "settle": settle, "approach_speed": approach_speed,
              "final_pause": final_pause},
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

    The defaults are probing patterns that determine their surfaces (the
    sample logs and ``benchmarks/bench_roundtrip.py`` use them): every contact
    ends in a lift-off above the spring compression into free air, at least
    every 10 s, because the sensor offset's slow drift can only be measured
    there; and each path sees its surface's curvature in the directions that
    fix it (``docs/simulator.md``, "Designing a session").

    Parameters
    ----------
    scene_name : str
        ``"plane"``: three vertical raster lines. ``"cylinder"``: the thesis
        circle with a lift-off every 10 s (``"touch-and-go"``). ``"sphere"``:
        three vertical raster lines 150 mm apart (a circle would see a nearly
        planar ring, which fixes the radius only through the normals).
        ``"multi"``: a line across the V-groove, then on the post one across
        near its top, one down its crest and one back across near its
        bottom. Other scenes: ``"touch-and-go"``.
    kind : {"circle", "touch-and-go", "raster", "hold"}, optional
        ``circle``: the thesis circle as in section 6.2 (starting at once,
        the PI searching; no lift-off). ``touch-and-go``: the same circle,
        starting on contact, with a lift-off every 10 s. ``raster``: the
        scene's raster lines (the plane's for scenes without their own).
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
    if kind is None:
        kind = {"plane": "raster", "multi": "raster", "sphere": "raster"}.get(scene_name,
                                                                               "touch-and-go")
    if kind == "circle":
        return circle_trajectory(robot, speed=speed)
    if kind == "touch-and-go":
        return circle_trajectory(robot, speed=speed, wait_for_contact=True,
                                 approach_speed=0.02, lift_every=10.0 / speed)
    if kind == "hold":
        return hold_trajectory(robot, duration=60.0 / speed)
    if kind != "raster":
        raise ValueError(f"kind: expected circle, touch-and-go, raster or hold, got {kind!r}")
    if scene_name == "multi":
        # up across the groove's two faces (and the concave edge) at x = 100 mm,
        # then across the post near its top (x = 300 to 380 mm, up to its crest at
        # 375 mm), down along it at the crest and back across it near its bottom:
        # two arcs at different heights and a line along the axis
        return raster_trajectory(
            robot, start_offset=(0.0, 0.0, -0.04), line_direction=(0.0, 0.0, 1.0),
            step_direction=(1.0, 0.0, 0.0), lines=np.array([0.10, 0.30, 0.30, 0.30]),
            line_directions=[(0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0),
                             (-1.0, 0.0, 0.0)],
            line_length=0.08, speed=0.008 * speed, lift=0.03, settle=1.0,
            transfer_speed=0.05 * speed)
    if scene_name == "sphere":
        # three vertical lines, 150 mm apart towards -x: arcs in three parallel
        # planes, whose depths fix the curvature across them
        return raster_trajectory(
            robot, start_offset=(0.0, 0.0, -0.08), line_direction=(0.0, 0.0, 1.0),
            step_direction=(-1.0, 0.0, 0.0), lines=np.array([0.0, 0.15, 0.30]),
            line_length=0.16, speed=0.025 * speed, lift=0.03, settle=1.0,
            transfer_speed=0.05 * speed)
    # the thesis plane: vertical lines, which keep their depth on it, stepping
    # towards base +x (towards -x joint 1 turns further and the wrist, at
    # q5 of about 20 deg after the 45 deg reorientation, runs into q5 = 0)
    return raster_trajectory(
        robot, start_offset=(0.0, 0.0, -0.05), line_direction=(0.0, 0.0, 1.0),
        step_direction=(1.0, 0.0, 0.0), line_length=0.10, n_lines=3, spacing=0.04,
        speed=0.01 * speed, lift=0.03, transfer_speed=0.03 * speed)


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


__all__ = [
    "THESIS_START",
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
