"""Time-stamp checks and run assembly shared by every reader.

A reader parses its file into columns and hands them here:
:func:`split_time` applies the defect table to the time stamps (stamps that
are not finite, non-monotonic or duplicated stamps, several runs
concatenated), :func:`gap_note` and :func:`invalid_note` report lost samples
and NaN/Inf rows, and :func:`build_logs` turns the columns into one
:class:`~surfid.session.ProbeLog` per run with every note attached. Nothing
is dropped, split or repaired without a :class:`~surfid.session.Note`, and
nothing is merged silently. See ``docs/formats/adding-a-reader.md``.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from surfid.errors import LogFormatError
from surfid.io.base import ReadOptions
from surfid.io.text import list_lines
from surfid.session import Note, ProbeLog

GAP_FACTOR = 1.5
"""A step longer than this many nominal periods is a gap (lost samples)."""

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
    return float(np.median(d)) if d.size else float("nan")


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
    return runs, notes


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
    lost = int(np.sum(np.round(d[gaps] / period)) - gaps.size)
    return Note(
        kind="gap",
        message=(
            f"{loc.path}: {gaps.size} {loc.label}time gap(s) longer than "
            f"{GAP_FACTOR} x {period:.6g} s (about {lost} lost samples); largest "
            f"{d[big]:.6g} s, after {loc.where(big)}; gaps after "
            f"{loc.places(gaps)}"
        ),
        line=loc.line(big),
        count=int(gaps.size),
    )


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
) -> list[ProbeLog]:
    """Check the time stamps and build one :class:`ProbeLog` per run.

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
    keep, t_notes = finite_time(t, loc)
    cols = {"q": q, "wrench": wrench, "q_ref": q_ref, "qd": qd, "tau": tau}
    if keep is not None:
        t = t[keep]
        cols = {k: (None if v is None else v[keep]) for k, v in cols.items()}
        loc = loc.take(keep)
        if t.shape[0] == 0:
            raise LogFormatError(
                "no sample has a finite time stamp: expected numbers in the t column",
                path=loc.path,
            )
    period = nominal_period(t, declared_period)
    runs, s_notes = split_time(t, loc, options, period)
    file_notes = [*notes, *t_notes, *s_notes]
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
        valid = finite_rows(
            sub["q"], sub["wrench"], sub["q_ref"], sub["qd"], sub["tau"]
        )
        for note in (invalid_note(valid, rloc), gap_note(tr, rloc, period)):
            if note is not None:
                run_notes.append(note)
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
