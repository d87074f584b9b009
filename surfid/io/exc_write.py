"""The Exc_handler text writer, the exact inverse of :func:`surfid.io.exc.read`."""

from __future__ import annotations

import os
from typing import BinaryIO

import numpy as np

from surfid._files import atomic_writer
from surfid.io.exc import _KEY_VALUE, GROUPS
from surfid.io.records import ProbeLog
from surfid.io.runs import nominal_period
from surfid.io.text import format_rows
from surfid.robot.coupling import motors_from_joints
from surfid.robot.model import RobotModel

_WRITER_KEYS = {"robot", "h", "columns"}


def _header_lines(log: ProbeLog, robot: RobotModel, columns: list[str]) -> list[str]:
    h = log.meta.get("h")
    if h is None:
        period = nominal_period(log.t)
        h = repr(period) if np.isfinite(period) else None
    lines = ["% Exc_handler log", f"% robot: {log.robot or robot.name}"]
    if h is not None:
        lines.append(f"% h: {h}")
    for key, value in log.meta.items():
        if key.lower() in _WRITER_KEYS or not _KEY_VALUE.match(f"{key}: x"):
            continue
        value = " ".join(str(value).split())
        lines.append(f"% {key}: {value}")
    lines.append("% columns: " + " ".join(columns))
    return lines


def write(log: ProbeLog, path: str | os.PathLike[str], robot: RobotModel) -> None:
    """Write ``log`` as an Exc_handler text log, the exact inverse of :func:`read`.

    Joint values are written in motor radians (``motors_from_joints``), the
    wrench in the raw left-handed axes with moments in the robot's raw
    torque unit (N·dm), motor torques as they are. The header carries the
    robot, ``h``, the log's metadata and a ``% columns:`` line naming the
    columns written (optional groups the log does not have are left out).
    Numbers are written with the shortest text that reads back to the same
    float. The file is written atomically; the output is byte-identical for
    the same input.

    Parameters
    ----------
    log : ProbeLog
        In SI.
    path : path-like
        Destination (replaced if it exists).
    robot : RobotModel
        For the motor and raw-sensor conversions.
    """
    columns = ["t"]
    blocks = [log.t[:, None]]
    for group, cols in GROUPS.items():
        value = getattr(log, group)
        if value is None:
            continue
        columns.extend(cols)
        if group in ("q", "q_ref", "qd"):
            blocks.append(motors_from_joints(robot, value))
        elif group == "wrench":
            blocks.append(value / robot.sensor.raw_signs)
        else:
            blocks.append(value)
    head = "\n".join(_header_lines(log, robot, columns)) + "\n"

    def emit(f: BinaryIO) -> None:
        f.write(head.encode("utf-8"))
        step = 20000
        for start in range(0, log.n, step):
            rows = np.concatenate([b[start : start + step] for b in blocks], axis=1)
            for text in format_rows(rows):
                f.write(text.encode("ascii"))

    with atomic_writer(path) as f:
        emit(f)
