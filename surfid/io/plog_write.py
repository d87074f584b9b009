"""The Pålsjö log writer, the inverse of :func:`surfid.io.plog.read`."""

from __future__ import annotations

import os
from typing import BinaryIO

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._files import atomic_writer
from surfid._validate import as_wrench
from surfid.io.plog import _KEY
from surfid.io.records import ProbeLog
from surfid.io.runs import (
    nominal_period,
)
from surfid.io.text import (
    format_rows,
)
from surfid.robot.coupling import motors_from_joints
from surfid.robot.model import RobotModel

_READER_KEYS = {"palsjo", "robot", "alignment"}


def _period_text(t: NDArray[np.float64]) -> str | None:
    p = nominal_period(t)
    return None if not np.isfinite(p) else repr(float(f"{p:.9g}"))


def write(
    log: ProbeLog,
    path: str | os.PathLike[str],
    robot: RobotModel,
    *,
    force_t: ArrayLike | None = None,
    force_raw: ArrayLike | None = None,
) -> None:
    """Write ``log`` as a Pålsjö log, the inverse of :func:`read`.

    The joints are written at the log's stamps in motor radians; the force
    either at the same stamps (from ``log.wrench``) or, when ``force_t`` and
    ``force_raw`` are given, as a signal at its own rate (the simulator writes
    1 kHz forces this way; reading such a file filters and interpolates them
    onto the joint stamps). Forces go in the raw left-handed axes with
    moments in N·dm (``unit=N,Ndm``). Lines are in time order, joints before
    force at equal stamps. Deterministic and atomic.

    Parameters
    ----------
    log : ProbeLog
        In SI.
    path : path-like
        Destination (replaced if it exists).
    robot : RobotModel
        For the motor and raw-sensor conversions.
    force_t : array-like, shape (m,), optional
        Time stamps of the force signal [s], strictly increasing.
    force_raw : array-like, shape (m, 6), optional
        The force signal at ``force_t``: wrench [N, N·m] in frame S, in SI
        like every ProbeLog (the writer converts it to the raw lab axes and
        units). Give both or neither.

    Raises
    ------
    ValueError
        Only one of ``force_t``/``force_raw`` given, or their shapes disagree.
    """
    if (force_t is None) != (force_raw is None):
        raise ValueError("force_t and force_raw: expected both or neither")
    if force_t is None:
        ft, fw = log.t, log.wrench
    else:
        ft = np.asarray(force_t, dtype=np.float64)
        fw = as_wrench(force_raw, "force_raw")
        if ft.ndim != 1 or fw.shape != (ft.shape[0], 6):
            raise ValueError(
                "force_t, force_raw: expected shapes (m,) and (m, 6), got "
                f"{ft.shape} and {fw.shape}"
            )
        if ft.shape[0] > 1 and np.any(np.diff(ft) <= 0):
            raise ValueError("force_t: expected strictly increasing time stamps")
    factor = np.sign(robot.sensor.raw_signs) * np.array([1, 1, 1, 0.1, 0.1, 0.1])
    joints = np.column_stack([log.t, motors_from_joints(robot, log.q)])
    force = np.column_stack([ft, fw / factor])
    lines = [
        f"#PALSJO {log.meta.get('palsjo', '1') or '1'}",
        f"#robot {log.robot or robot.name}",
    ]
    for key, value in log.meta.items():
        if (
            key in _READER_KEYS
            or key.startswith("signal.")
            or not _KEY.match(f"#{key}".encode())
        ):
            continue
        lines.append(f"#{key} {' '.join(str(value).split())}".rstrip())
    for label, t, decl in (
        ("joints", log.t, "unit=motor_rad fields=j1,j2,j3,j4,j5,j6"),
        ("force", ft, "unit=N,Ndm fields=fx,fy,fz,mx,my,mz"),
    ):
        period = _period_text(t)
        lines.append(
            f"#signal {label}" + (f" period={period}" if period else "") + f" {decl}"
        )
    head = "\n".join(lines) + "\n"
    text_j = "".join(format_rows(joints, prefix="joints ")).splitlines(keepends=True)
    text_f = "".join(format_rows(force, prefix="force ")).splitlines(keepends=True)
    order = np.argsort(np.concatenate([log.t, ft]), kind="stable")
    merged = text_j + text_f

    def emit(f: BinaryIO) -> None:
        f.write(head.encode("utf-8"))
        step = 20000
        for start in range(0, order.size, step):
            f.write(
                "".join(merged[i] for i in order[start : start + step].tolist()).encode(
                    "ascii"
                )
            )

    with atomic_writer(path) as f:
        emit(f)
