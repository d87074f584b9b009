"""Joint- and Cartesian-space waypoint trajectories and waypoint files.

The file format is in ``docs/simulator.md``. Importable from
:mod:`surfid.sim.trajectory`.
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from surfid.robot.model import RobotModel
from surfid.sim.motion import THESIS_START, Trajectory, TrajectoryFileError, _poses, _start_pose
from surfid.units import DEG, MM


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
