"""ROS 2 bag messages to a ProbeLog: time stamps, frames and the force alignment.

Stamps to seconds with the checks of the defect table, the wrench from its
frame to the sensor frame S, and the interpolation of the wrench onto the
joint time base. :mod:`surfid.io.ros2` decodes the bag.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from surfid.errors import LogFormatError
from surfid.io.base import ReadOptions
from surfid.io.records import Note
from surfid.io.text import snippet
from surfid.robot import forward_kinematics, tcp2sensor, transform_wrench
from surfid.robot.model import RobotModel

SENSOR_FRAMES = ("sensor", "S", "ft_sensor", "ft_frame", "jr3")
"""frame_id values naming the sensor frame S (used as they are)."""
FLANGE_FRAMES = ("flange", "tool0")
"""frame_id values naming the flange, DH frame 6 of the robot model."""
TCP_FRAMES = ("tcp",)
"""frame_id values naming the tip-ball centre at the free length."""
BASE_FRAMES = ("base", "base_link")
"""frame_id values naming the robot base (frame 0)."""


# ---------------------------------------------------------------------------
# Time, frames and alignment


def _seconds(stamps: list[int], t0: int, path: Path, topic: str) -> NDArray[np.float64]:
    """Stamps [ns] as seconds after ``t0``, refusing values no int64 can hold.

    Log times are unsigned 64-bit in MCAP; a damaged one may exceed int64.
    (Stamps too far from ``t0`` for ROS time are refused afterwards by the
    shared rule, :func:`surfid.io.runs.usable_time`.)
    """
    if not stamps:
        return np.zeros(0)
    lo, hi = min(stamps), max(stamps)
    if lo < -(2**63) or hi >= 2**63 or hi - t0 >= 2**63 or lo - t0 < -(2**63):
        k = stamps.index(hi if hi - t0 >= 2**63 or hi >= 2**63 else lo)
        raise LogFormatError(
            f"topic {topic}: message {k} has stamp {stamps[k]} ns, beyond the range "
            "of a signed 64-bit nanosecond count: expected ROS time",
            path=path,
        )
    return (np.array(stamps, np.int64) - t0) / 1e9


def _monotonic(t, path: Path, topic: str, options: ReadOptions, notes: list[Note]):
    """Rows to keep: stamps must exceed every earlier one (else raise if 'error')."""
    keep = np.ones(t.shape[0], bool)
    if t.shape[0] < 2 or np.all(np.diff(t) > 0):
        return keep
    keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    bad = int(np.flatnonzero(~keep)[0])
    if options.time_repair == "error":
        raise LogFormatError(
            f"topic {topic}: message {bad} has stamp {t[bad]:.9f} s, not after the "
            "previous "
            f"({t[bad - 1]:.9f} s): expected increasing stamps; pass "
            "time_repair='repair' "
            "to drop such messages",
            path=path,
        )
    notes.append(
        Note(
            kind="repair",
            message=(
                f"{path}: dropped {int((~keep).sum())} {topic} message(s) whose stamp "
                "does not "
                f"increase (first: message {bad})"
            ),
            count=int((~keep).sum()),
        )
    )
    return keep


def _frame2sensor(robot: RobotModel, frame: str) -> NDArray[np.float64] | None:
    """Constant transform from ``frame`` to S, or None for the base frame."""
    name = frame.lstrip("/")
    if name in SENSOR_FRAMES:
        return np.eye(4)
    if name in FLANGE_FRAMES:
        return np.linalg.inv(robot.sensor.sensor2flange())
    if name in TCP_FRAMES:
        return tcp2sensor(robot)
    if name in BASE_FRAMES:
        return None
    known = ", ".join(SENSOR_FRAMES + FLANGE_FRAMES + TCP_FRAMES + BASE_FRAMES)
    raise ValueError(
        f"frame_id {snippet(frame)} is not a known frame: expected one of {known}"
    )


def _to_sensor(
    w, frames, topic: str, tw, tj, q, robot, path, notes
) -> NDArray[np.float64]:
    """Wrench (m, 6) given per message in ``frames`` (m,), expressed in S."""
    out = np.array(w)
    for frame in sorted(set(frames.tolist())):
        sel = frames == frame
        try:
            a2s = _frame2sensor(robot, frame)
        except ValueError as err:
            raise LogFormatError(f"topic {topic}: {err}", path=path) from err
        if a2s is None:
            order = np.argsort(tj, kind="stable")  # np.interp needs increasing stamps
            first = np.concatenate([[True], np.diff(tj[order]) > 0])
            qw = _interp(tw[sel], tj[order][first], q[order][first])
            ok = np.all(np.isfinite(qw), axis=1)
            base2s = np.full((qw.shape[0], 4, 4), np.nan)
            base2s[ok] = np.linalg.inv(forward_kinematics(robot, qw[ok], "sensor"))
            out[sel] = transform_wrench(w[sel], base2s)
            notes.append(
                Note(
                    kind="info",
                    message=(
                        f"{path}: {topic} in frame {frame!r} transformed into S with "
                        "the "
                        "forward kinematics at joint angles interpolated to the wrench "
                        "stamps"
                    ),
                )
            )
        elif not np.array_equal(a2s, np.eye(4)):
            out[sel] = transform_wrench(w[sel], a2s)
            notes.append(
                Note(
                    kind="info",
                    message=(
                        f"{path}: {topic} in frame {frame!r} transformed into S with "
                        "the "
                        f"robot model ({robot.name})"
                    ),
                )
            )
    return out


def _interp(x: NDArray[np.float64], xp: NDArray[np.float64], fp: NDArray[np.float64]):
    """Linear interpolation of the columns of ``fp`` (m, k) at ``x``; NaN outside."""
    out = np.full((x.shape[0], fp.shape[1]), np.nan)
    if xp.shape[0] == 0:
        return out
    for j in range(fp.shape[1]):
        out[:, j] = np.interp(x, xp, fp[:, j], left=np.nan, right=np.nan)
    return out


def _align(tj, tw, w, path: Path, topic: str) -> tuple[NDArray[np.float64], list[Note]]:
    """The wrench at the joint stamps (n, 6), NaN where not covered.

    The Palsjo method (:func:`surfid.io.plog.align_force`, ``docs/formats/plog.md``):
    zero-phase low-pass against aliasing if the wrench is faster, then linear
    interpolation. The joint stamps may still be unsorted here (time defects
    are handled afterwards), so the alignment runs on the sorted unique stamps.
    """
    from surfid.io.plog import align_force
    from surfid.io.runs import nominal_period

    if tw.shape[0] < 2:
        raise LogFormatError(
            f"topic {topic}: {tw.shape[0]} message(s), expected at least 2", path=path
        )
    order = np.argsort(tj, kind="stable")
    stamps, inverse = np.unique(tj[order], return_inverse=True)
    period_j = nominal_period(stamps)
    if not np.isfinite(period_j):
        period_j = nominal_period(tw)
    try:
        on_stamps, _, method = align_force(stamps, tw, w, period_j, nominal_period(tw))
    except ValueError as err:
        raise LogFormatError(f"topic {topic}: cannot align: {err}", path=path) from err
    out = np.empty((tj.shape[0], 6))
    out[order] = on_stamps[inverse]
    notes = [Note(kind="info", message=f"{path}: {topic} aligned: {method}")]
    bad = int(np.count_nonzero(~np.all(np.isfinite(out), axis=1)))
    if bad:
        notes.append(
            Note(
                kind="warning",
                message=(
                    f"{path}: {bad} joint sample(s) outside the {topic} time span, in "
                    "its gaps or next to a NaN wrench: wrench NaN, flagged invalid"
                ),
                count=bad,
            )
        )
    return out, notes
