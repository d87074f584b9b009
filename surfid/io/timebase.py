"""Time-stamp checks shared by every reader: period, defects, runs and gaps.

:class:`Locator` says where a sample is in its file; :func:`usable_time`,
:func:`checked_period` and :func:`split_time` apply the defect table to the
time stamps (stamps that are not finite, non-monotonic or duplicated stamps,
several runs concatenated) and :func:`gap_note` reports lost samples. The
value checks and the assembly of the runs are :mod:`surfid.io.runs` (which
re-exports these names). See ``docs/formats/adding-a-reader.md``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from surfid.errors import LogFormatError
from surfid.io.base import ReadOptions
from surfid.io.records import Note
from surfid.io.text import list_lines

if TYPE_CHECKING:
    pass

GAP_FACTOR = 1.5
"""A step longer than this many nominal periods is a gap (lost samples)."""

MAX_TIME_S = float(2**31 - 1)
"""Largest magnitude of a time stamp [s] a reader accepts (about 68 years).

ROS 2 time (``builtin_interfaces/msg/Time``, in session files and
``scene.mcap``) counts whole seconds in an int32, so stamps beyond ±(2^31 - 1)
s from t = 0 cannot be stored, and their nanoseconds would not fit an int64
either. Stamps since the start of a log and Unix times up to 2038 are inside.
A finite stamp outside is an error naming its line, or with
``time_repair="repair"`` the sample is dropped (a ``repair`` note)."""

MIN_RUN_SAMPLES = 3
"""Fewest samples a run made by splitting the time stamps may have.

A split (``split_runs`` or ``time_repair="split"``) that leaves a shorter
run is refused: stamps in reverse or shuffled order are not runs cut by
restarts, and thousands of one-sample runs would take minutes to write."""

MAX_SPLIT_RUNS = 100
"""Most runs one file may be split into (more is refused, as above)."""

JOINT_LIMIT_MARGIN = math.pi / 2
"""How far [rad] (90°) beyond a joint limit of the robot description a logged
joint angle (measured or reference) may lie before the sample is flagged
invalid: encoders read a little past soft limits, a value this far off is a
corrupted number. A joint without limits (infinite ones) is held to
:data:`MAX_UNLIMITED_JOINT` instead."""

MAX_UNLIMITED_JOINT = 1.0e4
"""Largest |angle| [rad] (about 1600 turns) a logged joint without limits may
read before the sample is flagged invalid: no multi-turn joint gets near it, a
corrupted number (the fuzz suite's 9e27 rad on the unlimited joint 3) does."""

PERIOD_TOLERANCE = 10.0
"""A declared sample period further than this factor from the median time step
is not believed: the median step is used, with a warning note."""

Rows = slice | NDArray[np.int64]


@dataclass(frozen=True)
class Locator:
    """Maps a row of the parsed table to a place in the file, for messages.

    Attributes
    ----------
    path : str
        The file.
    lines : ndarray of int, shape (n,), or None
        1-based line of every row (text formats); ``None`` for binary formats,
        whose rows are named by their 0-based sample index.
    label : str
        Prefix naming the signal (``"force "``), or ``""``.
    """

    path: str
    lines: NDArray[np.int64] | None = None
    label: str = ""

    def line(self, row: int) -> int | None:
        """1-based line of ``row``, or ``None``."""
        return None if self.lines is None else int(self.lines[row])

    def where(self, row: int) -> str:
        """``"file:line"`` or ``"file: sample k"``."""
        if self.lines is None:
            return f"{self.path}: {self.label}sample {row}"
        return f"{self.path}:{int(self.lines[row])}"

    def at(self, row: int) -> str:
        """``"sample k: "`` for binary formats, ``""`` for text ones.

        (A text format's error names the line in its ``file:line`` prefix.)
        """
        return "" if self.lines is not None else f"{self.label}sample {row}: "

    def places(self, rows: NDArray[np.int64]) -> str:
        """Lines (or samples) of several rows, shortened."""
        if self.lines is None:
            return f"{self.label}samples {list_lines(rows)}"
        return f"line(s) {list_lines(self.lines[rows])}"

    def take(self, rows: Rows) -> Locator:
        """The locator of a subset of rows."""
        return Locator(
            self.path, None if self.lines is None else self.lines[rows], self.label
        )


def nominal_period(t: NDArray[np.float64], declared: float | None = None) -> float:
    """The nominal sample period [s]: the declared one, else the median step.

    Returns ``nan`` when it cannot be known (fewer than two samples and
    nothing declared).

    Examples
    --------
    >>> nominal_period(np.array([0.0, 0.005, 0.010, 0.1]))
    0.005
    """
    if declared is not None and np.isfinite(declared) and declared > 0:
        return float(declared)
    if t.shape[0] < 2:
        return float("nan")
    d = np.diff(t)
    d = d[d > 0]
    return median(d) if d.size else float("nan")


def median(x: NDArray[np.float64]) -> float:
    """The median of a non-empty array, as :func:`numpy.median` gives it.

    The same partition and mean of the two middle values, without
    :func:`numpy.median`'s check for masked arrays, whose first call imports
    ``numpy.ma`` (50 ms of a log's first read).

    Examples
    --------
    >>> median(np.array([3.0, 1.0, 2.0])), median(np.array([4.0, 1.0, 2.0, 3.0]))
    (2.0, 2.5)
    """
    if np.isnan(x).any():
        return float(np.median(x))  # NaN, as numpy says
    n = x.shape[0]
    k = n // 2
    if n % 2:
        return float(np.partition(x, k)[k])
    p = np.partition(x, [k - 1, k])
    return float((p[k - 1] + p[k]) / 2.0)


def finite_time(
    t: NDArray[np.float64], loc: Locator
) -> tuple[NDArray[np.bool_] | None, list[Note]]:
    """Rows whose time stamp is finite (``None`` if all are), with the note.

    A sample whose time stamp is NaN/Inf cannot be placed in time; it is
    dropped and reported (kind ``"repair"``).
    """
    ok = np.isfinite(t)
    if ok.all():
        return None, []
    bad = np.flatnonzero(~ok)
    note = Note(
        kind="repair",
        message=(
            f"{loc.path}: dropped {bad.size} {loc.label}sample(s) whose time stamp is "
            f"NaN/Inf, at {loc.places(bad)}"
        ),
        line=loc.line(int(bad[0])),
        count=int(bad.size),
    )
    return ok, [note]


def usable_time(
    t: NDArray[np.float64], loc: Locator, options: ReadOptions
) -> tuple[NDArray[np.bool_] | None, list[Note]]:
    """Rows whose time stamp can be placed in time (``None`` if all can), with notes.

    Stamps that are NaN/Inf are dropped (:func:`finite_time`). Finite stamps
    whose magnitude exceeds :data:`MAX_TIME_S` raise :class:`LogFormatError`
    naming the first such line, or with ``time_repair="repair"`` are dropped
    with a ``repair`` note: the one rule every reader applies, so that every
    command refuses such stamps before doing any work.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time stamps [s] as parsed.
    loc : Locator
        Where each row is.
    options : ReadOptions

    Returns
    -------
    keep : ndarray of bool, shape (n,), or None
    notes : list of Note

    Examples
    --------
    >>> from surfid.io.base import ReadOptions
    >>> keep, notes = usable_time(np.array([0.0, 1e300, 0.01]), Locator("x.mat"),
    ...                           ReadOptions(time_repair="repair"))
    >>> keep.tolist(), notes[0].kind
    ([True, False, True], 'repair')
    """
    keep, notes = finite_time(t, loc)
    with np.errstate(invalid="ignore"):
        far = np.abs(t) > MAX_TIME_S
    far &= np.isfinite(t)
    if not far.any():
        return keep, notes
    bad = np.flatnonzero(far)
    row = int(bad[0])
    limit = f"±{MAX_TIME_S:.0f} s from t = 0 (ROS time: int32 seconds, up to 2038)"
    if options.time_repair != "repair":
        more = ""
        if bad.size > 1:
            more = f" ({bad.size} such stamps, at {loc.places(bad)})"
        raise LogFormatError(
            f"{loc.at(row)}{loc.label}time stamp {t[row]:.6g} s is outside {limit}"
            f"{more}: expected seconds since the start of the log or since 1970; "
            "pass time_repair='repair' (--time-repair repair) to drop such samples",
            path=loc.path,
            line=loc.line(row),
        )
    notes.append(
        Note(
            kind="repair",
            message=(
                f"{loc.path}: dropped {bad.size} {loc.label}sample(s) whose time stamp "
                f"is outside {limit} (time_repair='repair'), at {loc.places(bad)}"
            ),
            line=loc.line(row),
            count=int(bad.size),
        )
    )
    ok = ~far if keep is None else keep & ~far
    return ok, notes


def checked_period(
    t: NDArray[np.float64],
    declared: float | None,
    loc: Locator,
    line: int | None = None,
) -> tuple[float, list[Note]]:
    """The nominal period [s], distrusting a declared one far from the data.

    The declared period is used when it is within :data:`PERIOD_TOLERANCE`
    of the median time step; otherwise (``period=1e300``) the median step is
    used and a ``warning`` note says so. See :func:`nominal_period`.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Finite time stamps [s].
    declared : float or None
        From the header.
    loc : Locator
        For the note.
    line : int, optional
        Line of the declaration.

    Examples
    --------
    >>> p, notes = checked_period(np.arange(10) * 0.005, 1e300, Locator("x.plog"))
    >>> round(p, 6), notes[0].kind
    (0.005, 'warning')
    """
    measured = nominal_period(t)
    period = nominal_period(t, declared)
    if (
        declared is None
        or not np.isfinite(measured)
        or period == measured
        or measured / PERIOD_TOLERANCE <= period <= measured * PERIOD_TOLERANCE
    ):
        return period, []
    where = loc.path if line is None else f"{loc.path}:{line}"
    note = Note(
        kind="warning",
        message=(
            f"{where}: {loc.label}declared sample period {declared:.6g} s is more than "
            f"{PERIOD_TOLERANCE:g} times off the median time step {measured:.6g} s; "
            "the median step is used"
        ),
        line=line,
    )
    return measured, [note]


def split_time(
    t: NDArray[np.float64],
    loc: Locator,
    options: ReadOptions,
    period: float,
) -> tuple[list[Rows], list[Note]]:
    """Cut the rows into runs with strictly increasing time stamps.

    Two kinds of backward steps are told apart:

    - a **restart**: time jumps back to (or before) the first stamp of the
      current run, within half a period: several runs concatenated. Split
      into runs with ``options.split_runs`` (or ``time_repair="split"``),
      otherwise :class:`LogFormatError` naming the line.
    - any other step that does not increase (non-monotonic or duplicated
      stamps): :class:`LogFormatError` naming the line, or with
      ``time_repair="repair"`` the samples whose stamp does not exceed every
      earlier stamp of the run are dropped, or with ``"split"`` a new run
      starts there.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Finite time stamps [s].
    loc : Locator
        Where each row is, for messages.
    options : ReadOptions
    period : float
        Nominal sample period [s] (``nan`` if unknown).

    Returns
    -------
    runs : list of slice or ndarray of int
        Rows of each run, in file order.
    notes : list of Note
        One note per kind of action taken.
    """
    n = t.shape[0]
    if n < 2:
        return [slice(0, n)], []
    d = np.diff(t)
    steps = np.flatnonzero(d <= 0)
    if steps.size == 0:
        return [slice(0, n)], []
    half = 0.5 * period if np.isfinite(period) else 0.0
    split_restarts = options.split_runs or options.time_repair == "split"
    notes: list[Note] = []

    # 1. restarts: time goes back to the start of the current run
    starts = [0]
    restarts = []
    for i in steps.tolist():
        row = i + 1
        if d[i] < 0 and t[row] <= t[starts[-1]] + half and row - starts[-1] >= 2:
            restarts.append(row)
            starts.append(row)
    if len(starts) > MAX_SPLIT_RUNS and split_restarts:  # refuse before the work
        _check_split([slice(a, b) for a, b in itertools.pairwise([*starts, n])], loc)
    if restarts and not split_restarts:
        row = restarts[0]
        raise LogFormatError(
            f"{loc.at(row)}{loc.label}time restarts at {t[row]:.6g} s after "
            f"{t[row - 1]:.6g} s: several runs "
            "concatenated in one file; pass split_runs=True (--split-runs) to read "
            "them as separate runs",
            path=loc.path,
            line=loc.line(row),
        )
    if restarts:
        notes.append(
            Note(
                kind="split",
                message=(
                    f"{loc.path}: {loc.label}time restarts {len(restarts)} time(s), at "
                    f"{loc.places(np.array(restarts))}: split into "
                    f"{len(restarts) + 1} runs"
                ),
                line=loc.line(restarts[0]),
                count=len(restarts) + 1,
            )
        )
    bounds = [*starts, n]
    segments: list[Rows] = [slice(a, b) for a, b in itertools.pairwise(bounds)]

    # 2. non-monotonic or duplicated stamps inside each run
    runs: list[Rows] = []
    dropped: list[NDArray[np.int64]] = []
    cuts: list[int] = []
    for seg in segments:
        a, b = seg.start, seg.stop
        bad = np.flatnonzero(np.diff(t[a:b]) <= 0) + a + 1
        if bad.size == 0:
            runs.append(seg)
            continue
        if options.time_repair == "error":
            row = int(bad[0])
            what = "duplicates" if t[row] == t[row - 1] else "is before"
            raise LogFormatError(
                f"{loc.at(row)}{loc.label}time stamp {t[row]:.9g} s {what} "
                "the previous one "
                f"({t[row - 1]:.9g} s at {loc.where(row - 1)}): expected strictly "
                "increasing time; pass time_repair='repair' to drop such samples or "
                "'split' to start a new run there",
                path=loc.path,
                line=loc.line(row),
            )
        if options.time_repair == "repair":
            seg_t = t[a:b]
            prev_max = np.maximum.accumulate(seg_t)[:-1]
            keep = np.ones(b - a, dtype=bool)
            keep[1:] = seg_t[1:] > prev_max
            dropped.append(np.flatnonzero(~keep) + a)
            runs.append(np.flatnonzero(keep) + a)
        else:  # split
            edges = [a, *bad.tolist(), b]
            cuts.extend(bad.tolist())
            runs.extend(slice(x, y) for x, y in itertools.pairwise(edges))
    if dropped:
        rows = np.concatenate(dropped)
        notes.append(
            Note(
                kind="repair",
                message=(
                    f"{loc.path}: dropped {rows.size} {loc.label}sample(s) with "
                    "non-monotonic or duplicated time stamps "
                    "(time_repair='repair'), at "
                    f"{loc.places(rows)}"
                ),
                line=loc.line(int(rows[0])),
                count=int(rows.size),
            )
        )
    if cuts:
        notes.append(
            Note(
                kind="split",
                message=(
                    f"{loc.path}: {loc.label}time does not increase "
                    f"{len(cuts)} time(s), at "
                    f"{loc.places(np.array(cuts))}: a new run starts at each "
                    "(time_repair='split')"
                ),
                line=loc.line(cuts[0]),
                count=len(cuts),
            )
        )
    _check_split(runs, loc)
    return runs, notes


def _size(rows: Rows) -> int:
    return rows.stop - rows.start if isinstance(rows, slice) else int(rows.shape[0])


def _first(rows: Rows) -> int:
    return rows.start if isinstance(rows, slice) else int(rows[0])


def _check_split(runs: list[Rows], loc: Locator) -> None:
    """Refuse a split into too many runs or runs too short to be runs."""
    if len(runs) < 2:
        return
    short = [r for r in runs if _size(r) < MIN_RUN_SAMPLES]
    hint = (
        "the time stamps are out of order (reversed or shuffled?), not runs cut by "
        f"restarts: expected at most {MAX_SPLIT_RUNS} runs of at least "
        f"{MIN_RUN_SAMPLES} samples each; check the file's time column"
    )
    if short:
        starts = np.array([_first(r) for r in short], dtype=np.int64)
        raise LogFormatError(
            f"{loc.label}splitting the time stamps would make {len(runs)} runs, "
            f"{len(short)} of them with fewer than {MIN_RUN_SAMPLES} samples "
            f"(starting at {loc.places(starts)}): {hint}",
            path=loc.path,
            line=loc.line(int(starts[0])),
        )
    if len(runs) > MAX_SPLIT_RUNS:
        starts = np.array([_first(r) for r in runs[1:]], dtype=np.int64)
        raise LogFormatError(
            f"{loc.label}splitting the time stamps would make {len(runs)} runs, more "
            f"than {MAX_SPLIT_RUNS} (new runs at {loc.places(starts)}): {hint}",
            path=loc.path,
            line=loc.line(int(starts[0])),
        )


def gap_note(t: NDArray[np.float64], loc: Locator, period: float) -> Note | None:
    """A ``"gap"`` note listing steps longer than 1.5 nominal periods, or ``None``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Strictly increasing time stamps [s] of one run.
    loc : Locator
        Where each row is.
    period : float
        Nominal sample period [s].
    """
    if t.shape[0] < 2 or not np.isfinite(period):
        return None
    d = np.diff(t)
    gaps = np.flatnonzero(d > GAP_FACTOR * period)
    if gaps.size == 0:
        return None
    big = int(gaps[np.argmax(d[gaps])])
    with np.errstate(over="ignore", invalid="ignore"):
        lost_f = float(np.sum(np.round(d[gaps] / period)) - gaps.size)
    # beyond 2**53 a count of samples means nothing (and inf has no int)
    lost = f"about {int(lost_f)}" if lost_f < 2.0**53 else f"more than {2.0**53:.3g}"
    return Note(
        kind="gap",
        message=(
            f"{loc.path}: {gaps.size} {loc.label}time gap(s) longer than "
            f"{GAP_FACTOR} x {period:.6g} s ({lost} lost samples); largest "
            f"{d[big]:.6g} s, after {loc.where(big)}; gaps after "
            f"{loc.places(gaps)}"
        ),
        line=loc.line(big),
        count=int(gaps.size),
    )


