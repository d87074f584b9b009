"""Value checks and run assembly shared by every reader.

A reader parses its file into columns and hands them here:
:func:`split_time` applies the defect table to the time stamps (stamps that
are not finite, non-monotonic or duplicated stamps, several runs
concatenated), :func:`gap_note` and :func:`invalid_note` report lost samples
and NaN/Inf rows, and :func:`build_logs` turns the columns into one
:class:`~surfid.io.records.ProbeLog` per run with every note attached. Nothing
is dropped, split or repaired without a :class:`~surfid.io.records.Note`, and
nothing is merged silently. The time-stamp checks live in
:mod:`surfid.io.timebase`; their names are importable from here too. See
``docs/formats/adding-a-reader.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from surfid.errors import LogFormatError
from surfid.io.base import ReadOptions
from surfid.io.records import Note, ProbeLog
from surfid.io.timebase import (
    JOINT_LIMIT_MARGIN,
    MAX_TIME_S,
    MAX_UNLIMITED_JOINT,
    Locator,
    checked_period,
    gap_note,
    split_time,
    usable_time,
)

if TYPE_CHECKING:
    from surfid.robot.model import RobotModel

def invalid_note(
    valid: NDArray[np.bool_], loc: Locator, why: str = "NaN/Inf values"
) -> Note | None:
    """An ``"invalid"`` note counting the samples flagged invalid, or ``None``."""
    bad = np.flatnonzero(~valid)
    if bad.size == 0:
        return None
    return Note(
        kind="invalid",
        message=(
            f"{loc.path}: {bad.size} sample(s) flagged invalid ({why}), kept with "
            f"valid=False, at {loc.places(bad)}"
        ),
        line=loc.line(int(bad[0])),
        count=int(bad.size),
    )


COLUMN_LABELS: dict[str, tuple[str, ...]] = {
    "q": tuple(f"q{i}" for i in range(1, 7)),
    "q_ref": tuple(f"qr{i}" for i in range(1, 7)),
    "qd": tuple(f"qd{i}" for i in range(1, 7)),
    "tau": tuple(f"tau{i}" for i in range(1, 7)),
    "wrench": ("fx", "fy", "fz", "mx", "my", "mz"),
}
"""Names of the columns of each :class:`ProbeLog` field, for the notes."""

MAX_COLUMNS_LISTED = 6
"""Columns named in one ``invalid`` note (the rest are counted)."""


def value_validity(
    columns: Mapping[str, NDArray[np.float64] | None],
    loc: Locator,
    robot: RobotModel | None = None,
    *,
    action: str = "kept with valid=False",
) -> tuple[NDArray[np.bool_], list[Note]]:
    """Which samples hold only plausible values, with one note per reason.

    A sample is invalid if any of its values is NaN/Inf, if a force
    component exceeds the sensor's range (``robot.sensor.force_range``, the
    robot file's ``sensor.range_N``) or a moment component its moment range
    (``sensor.range_Nm``), or if a measured or reference joint angle lies
    more than :data:`JOINT_LIMIT_MARGIN` outside the robot's joint limits.
    Each reason gets one ``"invalid"`` note naming the first lines (or
    samples), the count and the columns concerned (never one note per
    sample).

    Parameters
    ----------
    columns : mapping
        ``ProbeLog`` field name (``"q"``, ``"wrench"``, ``"q_ref"``, ``"qd"``,
        ``"tau"``) -> array (n, 6) in SI, or None.
    loc : Locator
        Where each row is.
    robot : RobotModel, optional
        Ranges and limits; without it only NaN/Inf are flagged.
    action : str
        What happens to such samples, for the notes.

    Returns
    -------
    valid : ndarray of bool, shape (n,)
    notes : list of Note

    Examples
    --------
    >>> from surfid.robot import load_robot
    >>> w = np.zeros((3, 6)); w[1, 2] = 1e308; w[2, 0] = np.nan
    >>> robot = load_robot("irb2000")
    >>> valid, notes = value_validity({"wrench": w}, Locator("x.mat"), robot)
    >>> valid.tolist()
    [True, False, False]
    >>> print(notes[1].message.split(", kept")[0])
    x.mat: 1 sample(s) flagged invalid (force beyond the sensor range ±400 N)
    >>> print(notes[1].message.split("; ")[1])
    column(s) fz (1, first at sample 1)
    """
    present = {k: v for k, v in columns.items() if v is not None}
    if not present:
        raise ValueError("value_validity: expected at least one array")
    n = next(iter(present.values())).shape[0]
    checks: dict[str, list[tuple[str, NDArray[np.bool_]]]] = {}

    def add(why: str, label: str, bad: NDArray[np.bool_]) -> None:
        if bad.any():
            checks.setdefault(why, []).append((label, bad))

    with np.errstate(invalid="ignore"):
        for name, arr in present.items():
            finite = np.isfinite(arr)
            for j, label in enumerate(COLUMN_LABELS.get(name, ())):
                add("NaN/Inf values", label, ~finite[:, j])
        if robot is not None:
            w = present.get("wrench")
            if w is not None:
                fr, mr = robot.sensor.force_range, robot.sensor.torque_range
                for j, label in enumerate(COLUMN_LABELS["wrench"]):
                    rng, unit = (fr, "N") if j < 3 else (mr, "N·m")
                    kind = "force" if j < 3 else "moment"
                    add(f"{kind} beyond the sensor range ±{rng:g} {unit}", label,
                        np.isfinite(w[:, j]) & (np.abs(w[:, j]) > rng))
            lo = np.where(np.isfinite(robot.limits.minimum),
                          robot.limits.minimum - JOINT_LIMIT_MARGIN, -MAX_UNLIMITED_JOINT)
            hi = np.where(np.isfinite(robot.limits.maximum),
                          robot.limits.maximum + JOINT_LIMIT_MARGIN, MAX_UNLIMITED_JOINT)
            why = (f"joint angle more than {math.degrees(JOINT_LIMIT_MARGIN):g}° "
                   f"outside the joint limits (±{MAX_UNLIMITED_JOINT:g} rad without limits)")
            for name in ("q", "q_ref"):
                arr = present.get(name)
                if arr is None:
                    continue
                for j, label in enumerate(COLUMN_LABELS[name]):
                    x = arr[:, j]  # NaN/Inf are reported above, once
                    add(why, label, np.isfinite(x) & ((x < lo[j]) | (x > hi[j])))
    valid = np.ones(n, dtype=bool)
    notes = []
    for why, cols in checks.items():
        rows = np.zeros(n, dtype=bool)
        for _, bad in cols:
            rows |= bad
        valid &= ~rows
        idx = np.flatnonzero(rows)
        listed = []
        for label, bad in cols[:MAX_COLUMNS_LISTED]:
            first = int(np.argmax(bad))
            at = (f"line {loc.line(first)}" if loc.lines is not None
                  else f"{loc.label}sample {first}")
            listed.append(f"{label} ({int(bad.sum())}, first at {at})")
        if len(cols) > MAX_COLUMNS_LISTED:
            listed.append(f"and {len(cols) - MAX_COLUMNS_LISTED} more")
        notes.append(
            Note(
                kind="invalid",
                message=(
                    f"{loc.path}: {idx.size} {loc.label}sample(s) flagged invalid "
                    f"({why}), "
                    f"{action}, at {loc.places(idx)}; column(s) {', '.join(listed)}"
                ),
                line=loc.line(int(idx[0])),
                count=int(idx.size),
            )
        )
    return valid, notes


def revalidate(log: ProbeLog, robot: RobotModel, where: str | None = None) -> ProbeLog:
    """``log`` with :func:`value_validity` applied to its arrays (rows by sample).

    For readers whose samples were checked elsewhere (session files): the
    samples newly found implausible are flagged invalid, with the notes.

    Parameters
    ----------
    log : ProbeLog
    robot : RobotModel
    where : str, optional
        The file named in the notes (default ``log.source``).
    """
    valid, notes = value_validity(
        {"q": log.q, "wrench": log.wrench, "q_ref": log.q_ref, "qd": log.qd,
         "tau": log.tau},
        Locator(where or log.source),
        robot,
    )
    before = np.asarray(log.valid, bool)
    if not (before & ~valid).any():  # nothing that was valid is flagged now
        return log
    return dataclasses.replace(
        log, valid=before & valid, notes=log.notes + tuple(notes)
    )


def check_time(log: ProbeLog, options: ReadOptions, where: str) -> ProbeLog:
    """``log`` with the time-stamp rule of :func:`usable_time` applied.

    For readers whose stamps were checked elsewhere (session files, whose
    time origin comes from their metadata): stamps outside
    :data:`MAX_TIME_S` raise :class:`LogFormatError` naming the sample, or
    with ``time_repair="repair"`` are dropped with a note.
    """
    keep, notes = usable_time(log.t, Locator(where), options)
    if keep is None:
        return log
    if not keep.any():
        raise LogFormatError(
            "no sample has a usable time stamp: expected finite times within "
            f"±{MAX_TIME_S:.0f} s of the time origin",
            path=where,
        )
    return log.select(keep).with_notes(*notes)


def finite_rows(*arrays: NDArray[np.float64] | None) -> NDArray[np.bool_]:
    """True where every value of every (n, k) array is finite, shape (n,)."""
    ok: NDArray[np.bool_] | None = None
    for a in arrays:
        if a is None:
            continue
        f = np.isfinite(a).all(axis=1)
        ok = f if ok is None else ok & f
    if ok is None:
        raise ValueError("finite_rows: expected at least one array")
    return ok


def build_logs(
    *,
    t: NDArray[np.float64],
    q: NDArray[np.float64],
    wrench: NDArray[np.float64],
    q_ref: NDArray[np.float64] | None,
    qd: NDArray[np.float64] | None,
    tau: NDArray[np.float64] | None,
    loc: Locator,
    options: ReadOptions,
    declared_period: float | None,
    provenance: Mapping[str, str],
    meta: Mapping[str, str],
    notes: list[Note],
    robot: RobotModel | None = None,
) -> list[ProbeLog]:
    """Check the time stamps and values and build one :class:`ProbeLog` per run.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time [s] as parsed (may hold NaN and defects).
    q, wrench : ndarray, shape (n, 6)
        Joint angles [rad] and wrench [N, N·m] in S.
    q_ref, qd, tau : ndarray, shape (n, 6), or None
        Optional columns in SI (motor torques as logged).
    loc : Locator
        Where each row is in the file.
    options : ReadOptions
    declared_period : float or None
        Sample period from the header [s], if any.
    provenance : mapping
        ``source``, ``source_sha256``, ``format`` and ``robot``.
    meta : mapping
        Header metadata.
    notes : list of Note
        File-level notes (repairs, skips ...), attached to every run.
    robot : RobotModel, optional
        Sensor ranges and joint limits for :func:`value_validity` (without
        it only NaN/Inf values flag a sample invalid).

    Returns
    -------
    logs : list of ProbeLog
        One per run, ``run`` = 0, 1, ...

    Raises
    ------
    LogFormatError
        No samples at all, or time stamp defects the options do not allow.
    """
    if t.shape[0] == 0:
        raise LogFormatError(
            "no data samples: expected at least one data line", path=loc.path
        )
    keep, t_notes = usable_time(t, loc, options)
    cols = {"q": q, "wrench": wrench, "q_ref": q_ref, "qd": qd, "tau": tau}
    if keep is not None:
        t = t[keep]
        cols = {k: (None if v is None else v[keep]) for k, v in cols.items()}
        loc = loc.take(keep)
        if t.shape[0] == 0:
            raise LogFormatError(
                "no sample has a usable time stamp: expected finite numbers within "
                f"±{MAX_TIME_S:.0f} s in the t column",
                path=loc.path,
            )
    period, p_notes = checked_period(t, declared_period, loc)
    runs, s_notes = split_time(t, loc, options, period)
    file_notes = [*notes, *t_notes, *p_notes, *s_notes]
    logs = []
    for k, rows in enumerate(runs):
        run_notes = list(file_notes)
        tr = t[rows]
        sub = {name: (None if v is None else v[rows]) for name, v in cols.items()}
        rloc = loc.take(rows)
        if len(runs) > 1:
            first, last = rloc.where(0), rloc.where(tr.shape[0] - 1)
            run_notes.append(
                Note(
                    kind="split",
                    message=f"run {k} of {len(runs)}: {first} to {last}",
                    line=rloc.line(0),
                    count=int(tr.shape[0]),
                )
            )
        valid, v_notes = value_validity(sub, rloc, robot)
        run_notes.extend(v_notes)
        gap = gap_note(tr, rloc, period)
        if gap is not None:
            run_notes.append(gap)
        logs.append(
            ProbeLog(
                t=tr,
                q=sub["q"],
                wrench=sub["wrench"],
                valid=valid,
                q_ref=sub["q_ref"],
                qd=sub["qd"],
                tau=sub["tau"],
                meta=meta,
                notes=tuple(run_notes),
                run=k,
                **provenance,
            )
        )
    return logs


# The names defined here before the split (surfid.io.runs.X keeps working).
from surfid.io.timebase import (  # noqa: E402, F401
    GAP_FACTOR,
    MAX_SPLIT_RUNS,
    MIN_RUN_SAMPLES,
    PERIOD_TOLERANCE,
    _check_split,
    _first,
    _size,
    finite_time,
    nominal_period,
)
