"""Probing patterns: holding still, the thesis' circle, spirals and raster lines.

The circle (section 6.2) and the spiral take optional lift-offs (touch and go),
raster lines lift off and re-approach between lines (``docs/simulator.md``,
"Designing a session"). Importable from :mod:`surfid.sim.trajectory`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from surfid.robot.model import RobotModel
from surfid.sim.motion import THESIS_START, Trajectory, _poses, _smooth, _start_pose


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
