"""Pålsjö logs (``.plog``): several signals, each at its own rate, in one file.

``#signal NAME period= unit= fields=`` header lines declare the signals;
data lines ``NAME t v1 ... vn`` are interleaved in time order. surfid reads
the ``joints`` and ``force`` signals (others are listed in the metadata and
ignored) and puts the forces on the joint time stamps; see
``docs/formats/plog.md`` for the format, the units and the alignment.

Alignment (:func:`align_force`): the JR3 force signal is usually faster
(1 kHz) than the joints (200 Hz). Each contiguous stretch of force samples is
low-pass filtered with a zero-phase Butterworth filter (order 4, cut-off at
0.8 x the joint Nyquist frequency, :func:`scipy.signal.sosfiltfilt`) and
then linearly interpolated at the joint stamps. This keeps the 200 Hz joint
stamps exact (the joints are never resampled), adds no phase lag (the
forward-backward filter has none, so contact instants do not shift), and
decimates the force properly instead of aliasing its noise into the band
that survives. Forces no faster than the joints are only interpolated
(exactly copied where the stamps coincide). A joint sample with no force
sample on both sides within one force period is kept but flagged invalid;
nothing is extrapolated.
"""

from __future__ import annotations

import bisect
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from surfid.errors import LogFormatError
from surfid.io.base import ReadOptions
from surfid.io.exc_chunks import _fast_arrow
from surfid.io.plog_signals import (
    _force,
    _joints,
    _Signal,
    align_force,
)
from surfid.io.records import Note, ProbeLog
from surfid.io.runs import (
    Locator,
    checked_period,
    gap_note,
    invalid_note,
    split_time,
    usable_time,
    value_validity,
)
from surfid.io.text import (
    BadLine,
    BadLineTracker,
    HashedChunks,
    check_fields,
    decode_header,
    fallback_note,
    iter_lines,
    list_lines,
    shorten,
    snippet,
)
from surfid.robot.model import RobotModel

NAME = "plog"
EXTENSIONS = (".plog",)

_KEY = re.compile(rb"^#([A-Za-z_][\w.\-]*)(?:\s+(.*))?$")


def sniff(head: bytes, path: Path | None = None) -> bool:
    """Whether ``head`` starts like a Pålsjö log (``#PALSJO`` or ``#signal`` header).

    Examples
    --------
    >>> sniff(b"#PALSJO 1\\n#robot irb2000\\n")
    True
    >>> sniff(b"% Exc_handler log\\n")
    False
    """
    s = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if s.startswith(b"#PALSJO"):
        return True
    return s.startswith(b"#") and b"\n#signal " in b"\n" + s[:65536]


def _declare(path: str, line: int, raw: bytes) -> _Signal:
    text = decode_header(raw)[0].strip()
    tokens = text.split()
    if len(tokens) < 2:
        raise LogFormatError(
            "expected '#signal NAME period=... unit=... fields=...', got "
            f"{snippet(raw)}",
            path=path,
            line=line,
        )
    name, opts = tokens[1], {}
    for tok in tokens[2:]:
        key, eq, value = tok.partition("=")
        if not eq or not key:
            raise LogFormatError(
                f"signal {shorten(name)}: expected key=value, got {snippet(tok)}",
                path=path,
                line=line,
            )
        opts[key.lower()] = value
    fields = tuple(x for x in opts.get("fields", "").split(",") if x)
    if not fields:
        raise LogFormatError(
            f"signal {shorten(name)}: expected fields=f1,f2,... (the values in data "
            "order)",
            path=path,
            line=line,
        )
    period = None
    if "period" in opts:
        try:
            period = float(opts["period"])
        except ValueError:
            period = float("nan")
        if not (np.isfinite(period) and period > 0):
            raise LogFormatError(
                f"signal {shorten(name)}: period: expected a positive number [s], got "
                f"{snippet(opts['period'])}",
                path=path,
                line=line,
            )
    return _Signal(
        name, line, fields, period, opts.get("unit", ""), " ".join(tokens[2:])
    )


@dataclass
class _Parsed:
    signals: dict[str, _Signal]
    meta: dict[str, str]
    notes: list[Note]
    sha256: str


def _parse(path: str, options: ReadOptions) -> _Parsed:
    chunks = HashedChunks(path)
    signals: dict[str, _Signal] = {}
    by_bytes: dict[bytes, _Signal] = {}
    meta: dict[str, str] = {}
    tracker = BadLineTracker(path, options.skip_bad_lines)
    fallback_lines: list[int] = []
    known: tuple[int, list[bytes], str] | None = None  # signal names, for bad lines
    seen_first = False

    def one_line(line: int, raw: bytes) -> None:
        """The checks of one line (header, data or bad), as the lab's format says."""
        nonlocal seen_first, known
        s = raw.strip()
        if not s:
            return
        if not seen_first:
            seen_first = True
            if not s.startswith(b"#"):
                raise LogFormatError(
                    "expected a Pålsjö log starting with a '#PALSJO' or '#signal' "
                    f"header line, found {snippet(raw)}",
                    path=path,
                    line=line,
                )
        if s.startswith(b"#"):
            if _header_line(path, line, s, raw, signals, by_bytes, meta):
                fallback_lines.append(line)
            return
        parts = s.split()
        sig = by_bytes.get(parts[0])
        if sig is None:
            # computed once per set of signals, not per bad line (a file of
            # many declarations and many bad lines must not be quadratic)
            if known is None or known[0] != len(by_bytes):
                names = sorted(by_bytes)
                listing = shorten(", ".join(signals)) or "(none declared)"
                known = (len(by_bytes), names, listing)
            _, names, listing = known
            # a lone word that starts a signal name: a line cut short?
            k = bisect.bisect_left(names, parts[0])
            prefix = (
                len(parts) == 1 and k < len(names) and names[k].startswith(parts[0])
            )
            tracker.feed(
                [
                    BadLine(
                        line,
                        f"unknown signal {snippet(parts[0])}: expected one of "
                        f"{listing}",
                        raw,
                        cut_short=prefix,
                    )
                ],
                line,
            )
            return
        values, bad = check_fields(parts[1:], sig.width, line, raw)
        if bad is not None:
            problem = (
                f"signal {sig.name}: {bad.problem} (t and {sig.width - 1} values)"
            )
            tracker.feed([BadLine(line, problem, raw, bad.cut_short)], line)
            return
        if tracker.pending is not None:
            tracker.feed([], line)
        sig.rows.extend(values)
        sig.lines.append(line)

    for chunk, first in chunks:
        if first == 1:
            if b"\x00" in chunk[:65536]:
                raise LogFormatError(
                    "expected a Pålsjö log (text), found binary data (NUL bytes)",
                    path=path,
                    line=1,
                )
            chunk = chunk.removeprefix(b"\xef\xbb\xbf")  # UTF-8 byte order mark
        # the lines after the chunk's last '#' are usually plain data: parsed
        # signal by signal at once (_plain_data); otherwise, line by line
        k = chunk.rfind(b"#")
        end = -1 if k < 0 else chunk.find(b"\n", k)
        cut = 0 if k < 0 else (len(chunk) if end < 0 else end + 1)
        head, tail = chunk[:cut], chunk[cut:]
        for line, raw in iter_lines(head, first):
            one_line(line, raw)
        if tail:
            tail_first = first + head.count(b"\n")
            if not (seen_first and _plain_data(tail, tail_first, by_bytes, tracker)):
                for line, raw in iter_lines(tail, tail_first):
                    one_line(line, raw)
        for sig in signals.values():
            sig.flush()
    if chunks.size == 0:
        raise LogFormatError(
            "empty file: expected a Pålsjö log ('#PALSJO' header, '#signal' "
            "lines, data)",
            path=path,
        )
    notes = tracker.finish()
    note = fallback_note(path, fallback_lines)
    if note is not None:
        notes.append(note)
    return _Parsed(signals, meta, notes, chunks.sha256)


def _plain_data(tail: bytes, first: int, by_bytes: dict[bytes, _Signal],
                tracker: BadLineTracker) -> bool:
    """Parse whole lines of plain data at once; False (nothing done) if they are not.

    Plain: every line is a declared signal's name, one space, and that
    signal's ``t`` and values separated by single spaces, the last line ended.
    Each signal's lines are then parsed together by pyarrow's CSV reader (the
    Exc_handler reader's fast path, which accepts a number exactly when
    :func:`float` does and demands the field count on every line). Anything
    else (a blank line, a tab, an unknown name, a bad field, a line cut
    short) and the caller reads the lines one by one, with the usual checks
    and messages.
    """
    if b"\r" in tail or b"\t" in tail or b"(" in tail or not tail.endswith(b"\n"):
        return False
    groups: dict[bytes, tuple[list[bytes], list[int]]] = {}
    for i, ln in enumerate(tail[:-1].split(b"\n")):
        name, _, rest = ln.partition(b" ")
        g = groups.get(name)
        if g is None:
            if name not in by_bytes:
                return False
            g = groups[name] = ([], [])
        g[0].append(rest)
        g[1].append(i)
    parsed = []
    for name, (rests, idx) in groups.items():
        sig = by_bytes[name]
        got = _fast_arrow(b"\n".join(rests) + b"\n", sig.width)
        if got is None or got[1] != len(rests):
            return False
        parsed.append((sig, np.column_stack(got[0]), np.asarray(idx, np.int64) + first))
    if tracker.pending is not None:
        tracker.feed([], first)  # a good data line after a bad one, as line by line
    for sig, rows, lines in parsed:
        sig.flush()  # the rows read line by line before these
        sig.parts.append(rows)
        sig.line_parts.append(lines)
    return True


def _header_line(
    path: str,
    line: int,
    s: bytes,
    raw: bytes,
    signals: dict[str, _Signal],
    by_bytes: dict[bytes, _Signal],
    meta: dict[str, str],
) -> bool:
    """Apply one ``#`` line; True if its text was not UTF-8 (decoded as Latin-1)."""
    if s.startswith(b"#signal") and (len(s) == 7 or s[7:8].isspace()):
        sig = _declare(path, line, raw)
        fallback = decode_header(raw)[1]
        old = signals.get(sig.name)
        if old is not None:
            if old.declaration != sig.declaration:
                raise LogFormatError(
                    f"signal {shorten(sig.name)} declared again with different "
                    f"settings (first at line {old.line}): {snippet(old.declaration)} "
                    f"vs {snippet(sig.declaration)}",
                    path=path,
                    line=line,
                )
            return fallback
        signals[sig.name] = sig
        by_bytes[raw.split()[1]] = sig  # the bytes data lines start with
        return fallback
    m = _KEY.match(s)
    if m is None:  # '# comment'
        return False
    key = m.group(1).decode("ascii")
    value, fallback = decode_header(m.group(2) or b"")
    meta["palsjo" if key == "PALSJO" else key] = value.strip()
    return fallback


def read(
    path: str | os.PathLike[str], robot: RobotModel, options: ReadOptions | None = None
) -> list[ProbeLog]:
    """Read a Pålsjö log; one :class:`ProbeLog` per run, forces on the joint stamps.

    Parameters
    ----------
    path : path-like
        The ``.plog`` file.
    robot : RobotModel
        Gear ratios, coupling and sensor axes for the conversion to SI.
    options : ReadOptions, optional
        Defect handling.

    Returns
    -------
    logs : list of ProbeLog

    Raises
    ------
    LogFormatError
        Empty file, another format, no joints or force signal, bad
        declarations, a bad data line in the middle, time stamp defects the
        options do not allow; the message names the file and line.
    """
    options = options or ReadOptions()
    name = str(path)
    parsed = _parse(name, options)
    signals, meta, notes = parsed.signals, parsed.meta, list(parsed.notes)
    for required in ("joints", "force"):
        if required not in signals:
            raise LogFormatError(
                f"no {required!r} signal: expected a '#signal {required} "
                "period=... unit=... "
                f"fields=...' header line (declared: {', '.join(signals) or 'none'})",
                path=name,
            )
    tables = {k: sig.table() for k, sig in signals.items()}
    for k in ("joints", "force"):
        if tables[k][0].shape[0] == 0:
            raise LogFormatError(
                f"no {k!r} samples: expected data lines '{k} t v1 ... vn' "
                "after the header",
                path=name,
            )
    others = [k for k in signals if k not in ("joints", "force")]
    for k in others:
        sig = signals[k]
        meta[f"signal.{k}"] = f"{sig.declaration} samples={tables[k][0].shape[0]}"
    if len(others) == 1:
        k = others[0]
        notes.append(
            Note(
                kind="info",
                message=(
                    f"{name}:{signals[k].line}: signal {shorten(k)!r} "
                    f"({tables[k][0].shape[0]} samples) ignored"
                ),
                line=signals[k].line,
            )
        )
    elif others:  # one note, however many signals (a file may declare thousands)
        lines = [signals[k].line for k in others]
        notes.append(
            Note(
                kind="info",
                message=(
                    f"{name}: {len(others)} other signals ignored "
                    f"({shorten(', '.join(others))}), declared at line(s) "
                    f"{list_lines(lines)}"
                ),
                line=lines[0],
                count=len(others),
            )
        )
    jv, jl = tables["joints"]
    fv, fl = tables["force"]
    q = _joints(signals["joints"], jv[:, 1:], robot, name)
    w, f_notes = _force(signals["force"], fv[:, 1:], robot, name)
    notes.extend(f_notes)
    runs = {}
    for label, t, lines, decl in (
        ("joints", jv[:, 0], jl, signals["joints"].period),
        ("force", fv[:, 0], fl, signals["force"].period),
    ):
        loc = Locator(name, lines, f"{label} ")
        keep, t_notes = usable_time(t, loc, options)
        rows = np.arange(t.shape[0]) if keep is None else np.flatnonzero(keep)
        loc = loc.take(rows)
        if rows.size == 0:
            raise LogFormatError(
                f"no {label} sample has a usable time stamp (finite, within the "
                "range of ROS time)",
                path=name,
            )
        period, p_notes = checked_period(t[rows], decl, loc, signals[label].line)
        parts, s_notes = split_time(t[rows], loc, options, period)
        notes.extend(t_notes + p_notes + s_notes)
        runs[label] = ([rows[p] for p in parts], period)
    j_runs, pj = runs["joints"]
    f_runs, pf = runs["force"]
    if len(j_runs) != len(f_runs):
        raise LogFormatError(
            f"the joints split into {len(j_runs)} run(s) but the force into "
            f"{len(f_runs)}: "
            "cannot pair them",
            path=name,
        )
    robot_name = meta.get("robot") or robot.name
    if robot_name != robot.name:
        notes.append(
            Note(
                kind="warning",
                message=(
                    f"{name}: the log says robot {snippet(robot_name)}, converted with "
                    "the robot "
                    f"description {robot.name!r} ({robot.source})"
                ),
            )
        )
    logs = []
    methods = set()
    results = []
    for jr, fr in zip(j_runs, f_runs, strict=True):
        # implausible force samples (NaN/Inf, beyond the sensor range) are not
        # used: a 1e308 would spread through the filter onto good samples
        fvalid, f_notes = value_validity(
            {"wrench": w[fr]}, Locator(name, fl[fr], "force "), robot,
            action="not used for the alignment",
        )
        wf = np.where(fvalid[:, None], w[fr], np.nan)
        try:
            wj, covered, method = align_force(jv[jr, 0], fv[fr, 0], wf, pj, pf)
        except ValueError as err:
            raise LogFormatError(
                f"cannot align force and joints: {err}", path=name
            ) from err
        methods.add(method)
        results.append((jr, fr, wj, covered, f_notes))
    meta["alignment"] = "; ".join(sorted(methods))
    notes.append(Note(kind="info", message=f"{name}: {meta['alignment']}"))
    for k, (jr, fr, wj, covered, f_notes) in enumerate(results):
        run_notes = list(notes)
        tj = jv[jr, 0]
        jloc = Locator(name, jl[jr], "joints ")
        floc = Locator(name, fl[fr], "force ")
        if len(results) > 1:
            run_notes.append(
                Note(
                    kind="split",
                    message=(
                        f"run {k} of {len(results)}: {jloc.where(0)} to "
                        f"{jloc.where(tj.size - 1)}"
                    ),
                    line=jloc.line(0),
                    count=int(tj.size),
                )
            )
        joints_ok, j_notes = value_validity({"q": q[jr]}, jloc, robot)
        covered = covered & np.isfinite(wj).all(axis=1)
        valid = joints_ok & covered
        run_notes.extend(j_notes)
        run_notes.extend(f_notes)
        for note in (
            invalid_note(covered, jloc, "no valid force sample around the joint stamp"),
            gap_note(tj, jloc, pj),
            gap_note(fv[fr, 0], floc, pf),
        ):
            if note is not None:
                run_notes.append(note)
        logs.append(
            ProbeLog(
                t=tj,
                q=q[jr],
                wrench=wj,
                valid=valid,
                source=name,
                source_sha256=parsed.sha256,
                format=NAME,
                robot=robot_name,
                meta=meta,
                notes=tuple(run_notes),
                run=k,
            )
        )
    return logs


def write(
    log: ProbeLog,
    path: str | os.PathLike[str],
    robot: RobotModel,
    *,
    force_t: ArrayLike | None = None,
    force_raw: ArrayLike | None = None,
) -> None:
    """Write ``log`` as a Pålsjö log (:func:`surfid.io.plog_write.write`)."""
    from surfid.io.plog_write import write as _write

    _write(log, path, robot, force_t=force_t, force_raw=force_raw)


# The names defined here before the split (surfid.io.plog.X keeps working).
from surfid.io.plog_signals import (  # noqa: E402, F401
    CUTOFF_FRACTION,
    FILTER_ORDER,
    FORCE_UNITS,
    JOINT_UNITS,
    MAX_DECIMATION,
)
