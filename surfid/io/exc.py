"""Exc_handler text logs: ``%`` header, then one line of numbers per 5 ms sample.

The format, the units of every column and the defects handled are described
in ``docs/formats/exc.md`` (the lab's own description is
``lab-logs.md``, section 1). Reading converts once, here, to SI: measured and
reference motor radians to joint radians with the robot's gear ratios and
wrist coupling, motor velocities likewise, and the raw left-handed wrench
[N, N·dm] to the right-handed sensor frame S [N, N·m].

The data are parsed in chunks of :data:`surfid.io.text.CHUNK_BYTES` on up to
two threads. A chunk of plain lines (numbers separated by single spaces, as
Exc_handler writes them) is parsed by pyarrow's CSV reader, the fastest path;
any other chunk (tabs, runs of blanks, comments, blank lines, bad lines) by
the C parser of :func:`pandas.read_csv`; a chunk both reject is scanned line
by line to name the exact line. So a log never has to fit in memory as text,
and the parsed numbers are converted to SI chunk by chunk.
"""

from __future__ import annotations

import itertools
import os
import re
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from surfid.errors import LogFormatError
from surfid.io.base import ROWS_OBSERVER, ReadOptions
from surfid.io.exc_chunks import (  # the parsers: _work calls them by these names
    _Converter,
    _fast,
    _fast_arrow,
    _Layout,
    _scan,
    _Sink,
)
from surfid.io.records import Note, ProbeLog
from surfid.io.runs import Locator, build_logs
from surfid.io.text import (
    BadLine,
    BadLineTracker,
    HashedChunks,
    decode_header,
    fallback_note,
    iter_lines,
    list_lines,
    shorten,
    snippet,
)
from surfid.robot.model import RobotModel

NAME = "exc"
EXTENSIONS = (".txt", ".log", ".dat")

WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")
GROUPS: dict[str, tuple[str, ...]] = {
    "q_ref": tuple(f"qr{i}" for i in range(1, 7)),
    "q": tuple(f"q{i}" for i in range(1, 7)),
    "tau": tuple(f"tau{i}" for i in range(1, 7)),
    "qd": tuple(f"qd{i}" for i in range(1, 7)),
    "wrench": WRENCH_COLUMNS,
}
"""Column groups by :class:`~surfid.io.records.ProbeLog` field, in default order."""

DEFAULT_COLUMNS: tuple[str, ...] = ("t", *[c for g in GROUPS.values() for c in g])
"""The 31 columns assumed when the header has no ``% columns:`` line."""

REQUIRED_GROUPS = ("q", "wrench")
"""Groups that must be present (besides ``t``); the others are optional."""

WORKERS = 2
"""Threads parsing chunks (pandas' C parser releases the GIL while tokenizing)."""

# greedy value, stripped afterwards: a lazy one with a trailing \s*$ backtracks
# quadratically on a long line of blanks
_KEY_VALUE = re.compile(r"^([A-Za-z_][\w.\-]*)\s*:(.*)$", re.DOTALL)
_BOM = b"\xef\xbb\xbf"


def sniff(head: bytes, path: Path | None = None) -> bool:
    """Whether ``head`` (the first bytes of a file) looks like an Exc_handler log.

    True for text whose first non-blank line is a ``%`` header line (whatever
    the encoding of its comment text), or a line of at least two numbers.
    Binary data (NUL bytes) and other text are rejected.

    Parameters
    ----------
    head : bytes
        Up to 64 KiB from the start of the file.
    path : Path, optional
        Unused (content decides).

    Examples
    --------
    >>> sniff(b"% Exc_handler log\\n% h: 0.005\\n0.0 1 2\\n")
    True
    >>> sniff(b"#PALSJO 1\\n"), sniff(b"\\x89MCAP0\\r\\n"), sniff(b"")
    (False, False, False)
    """
    head = head.removeprefix(_BOM)
    if not head or b"\x00" in head:
        return False
    lines = head.split(b"\n")
    if len(lines) > 1 and not head.endswith(b"\n"):
        lines.pop()  # possibly cut in the middle
    for raw in lines:
        s = raw.strip()
        if not s:
            continue
        if s.startswith(b"%"):
            return True  # a comment: its text may be in any encoding
        tokens = s.split(b"%", 1)[0].split()
        if len(tokens) < 2:
            return False
        try:
            for x in tokens:
                if b"_" in x:
                    return False
                float(x)
        except ValueError:
            return False
        return True
    return False


@dataclass
class _Header:
    """The ``%`` header: metadata, with the line of each key."""

    meta: dict[str, str] = field(default_factory=dict)
    key_lines: dict[str, int] = field(default_factory=dict)
    notes: list[Note] = field(default_factory=list)
    last_line: int = 0
    fallback_lines: list[int] = field(default_factory=list)
    repeated: dict[str, list[int]] = field(default_factory=dict)

    def consume(self, path: str, chunk: bytes, first: int) -> int | None:
        """Parse the header lines at the start of ``chunk``.

        Returns the byte offset of the first data line, or ``None`` if the
        whole chunk is header.
        """
        pos = 0
        for line, raw in iter_lines(chunk, first):
            s = raw.strip()
            if s and not s.startswith(b"%"):
                return pos
            pos += len(raw) + 1
            self.last_line = line
            if not s:
                continue
            text, fallback = decode_header(s[1:])
            if fallback:
                self.fallback_lines.append(line)
            m = _KEY_VALUE.match(text.strip())
            if m is None:
                continue
            key, value = m.group(1), m.group(2).strip()
            if key in self.meta:
                self.repeated.setdefault(key, [self.key_lines[key]]).append(line)
            self.meta[key] = value
            self.key_lines[key] = line
        return None

    def finish(self, path: str) -> list[Note]:
        """The notes on the whole header: repeated keys, non-UTF-8 lines."""
        notes = list(self.notes)
        if self.repeated:
            keys = list(self.repeated)
            first = keys[0]
            lines = self.repeated[first]
            more = f" (and {len(keys) - 1} more key(s))" if len(keys) > 1 else ""
            notes.append(
                Note(
                    kind="warning",
                    message=(
                        f"{path}:{lines[1]}: header key {snippet(first)} given again "
                        f"({len(lines)} times, at lines {list_lines(lines)}){more}; "
                        f"using the last value {snippet(self.meta[first])}"
                    ),
                    line=lines[1],
                    count=sum(len(v) - 1 for v in self.repeated.values()),
                )
            )
        note = fallback_note(path, self.fallback_lines)
        if note is not None:
            notes.append(note)
        return notes

    def get(self, key: str) -> tuple[str, int] | None:
        """Value and line of ``key`` (case-insensitive), or ``None``."""
        for k, v in self.meta.items():
            if k.lower() == key:
                return v, self.key_lines[k]
        return None


def _layout(header: _Header, path: str) -> tuple[_Layout, list[Note]]:
    found = header.get("columns")
    notes: list[Note] = []
    if found is None:
        names = DEFAULT_COLUMNS
        line = None
    else:
        value, line = found
        names = tuple(x for x in re.split(r"[\s,]+", value) if x)
    lower = [n.lower() for n in names]
    seen: dict[str, int] = {}
    for i, n in enumerate(lower):
        if n in seen:
            raise LogFormatError(
                f"columns: {snippet(names[i])} named twice "
                f"(columns {seen[n] + 1} and {i + 1})",
                path=path,
                line=line,
                column=names[i],
            )
        seen[n] = i
    if "t" not in seen:
        raise LogFormatError(
            "columns: required column 't' (time [s]) is missing",
            path=path,
            line=line,
            column="t",
        )
    groups: dict[str, NDArray[np.intp]] = {}
    for group, cols in GROUPS.items():
        have = [c for c in cols if c in seen]
        if not have and group not in REQUIRED_GROUPS:
            continue
        missing = [c for c in cols if c not in seen]
        if missing:
            what = (
                "required"
                if group in REQUIRED_GROUPS
                else f"{cols[0]}..{cols[-1]} all present or all absent, so"
            )
            raise LogFormatError(
                f"columns: {what} column {missing[0]!r} is missing "
                f"(have: {shorten(' '.join(names))})",
                path=path,
                line=line,
                column=missing[0],
            )
        groups[group] = np.array([seen[c] for c in cols], dtype=np.intp)
    known = {"t", *[c for cols in GROUPS.values() for c in cols]}
    extra = [names[i] for i, n in enumerate(lower) if n not in known]
    if extra:
        notes.append(
            Note(
                kind="info",
                message=(
                    f"{path}:{line}: {len(extra)} extra column(s) ignored: "
                    f"{shorten(', '.join(extra))}"
                ),
                line=line,
                count=len(extra),
            )
        )
    return _Layout(len(names), seen["t"], groups, names), notes


_Result = tuple[
    list[NDArray[np.float64]], NDArray[np.int64], list[BadLine], int | None, int
]


def _work(chunk: bytes, ncol: int, stop_early: bool) -> _Result:
    """Parse one chunk on a worker thread, numbering its lines from 1.

    Returns the file's columns (in file units), the line of each row, the
    bad lines, the last data line and the number of lines in the chunk.
    """
    arrow = _fast_arrow(chunk, ncol)
    if arrow is not None:
        columns, n_lines = arrow
        lines = np.arange(1, n_lines + 1, dtype=np.int64)
        return columns, lines, [], (n_lines or None), n_lines
    # numpy counts newlines twice as fast as bytes.count
    newlines = int(np.count_nonzero(np.frombuffer(chunk, dtype=np.uint8) == 10))
    n_lines = newlines + (0 if chunk.endswith(b"\n") else 1)
    fast = _fast(chunk, 1, ncol, n_lines)
    if fast is None:
        values, lines, bad, last = _scan(chunk, 1, ncol, stop_early)
        columns = [values[:, j] for j in range(ncol)]
    else:
        columns, lines = fast
        bad, last = [], (int(lines[-1]) if lines.size else None)
    return columns, lines, bad, last, n_lines


def _not_exc(path: str, line: int, raw: bytes) -> LogFormatError:
    return LogFormatError(
        "expected an Exc_handler text log (a '%' header, then lines of "
        f"whitespace-separated numbers), found {snippet(raw)}",
        path=path,
        line=line,
    )


def _first_data_check(path: str, chunk: bytes, first: int) -> None:
    """Reject text that is plainly another format before parsing it as data.

    The first data line of an Exc_handler log starts with a number; a word
    there (``#PALSJO``, ``<?xml``, ``name,value``) means another format.
    """
    for line, raw in iter_lines(chunk[:65536], first):
        tokens = raw.split(b"%", 1)[0].split()
        if not tokens:
            continue
        try:
            float(tokens[0])
        except ValueError:
            raise _not_exc(path, line, raw) from None
        return


def read(
    path: str | os.PathLike[str], robot: RobotModel, options: ReadOptions | None = None
) -> list[ProbeLog]:
    """Read an Exc_handler text log; one :class:`ProbeLog` per run.

    Parameters
    ----------
    path : path-like
        The log.
    robot : RobotModel
        Gear ratios, coupling and sensor axes used for the conversion to SI.
    options : ReadOptions, optional
        Defect handling (skip bad lines, time repair, split runs).

    Returns
    -------
    logs : list of ProbeLog
        Usually one; several when runs are split.

    Raises
    ------
    LogFormatError
        Empty file, header only, binary data or another format, a missing
        column, a bad data line in the middle, non-monotonic time or
        concatenated runs (unless the options allow them). The message names
        the file and line.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from surfid.robot import load_robot
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "run.txt"
    >>> _ = p.write_text("% columns: t q1 q2 q3 q4 q5 q6 fx fy fz mx my mz\\n"
    ...                  "0 0 0 0 141.3717 125.6637 -125.6637 1 2 -4 0.5 0.5 0\\n")
    >>> [log] = read(p, load_robot("irb2000"))
    >>> np.round(np.degrees(log.q[0]), 3).tolist()
    [0.0, 0.0, 0.0, 90.0, 90.0, 0.0]
    >>> np.round(log.wrench[0], 12).tolist()  # fy and my negated, N·dm -> N·m
    [1.0, -2.0, -4.0, 0.05, -0.05, 0.0]
    """
    options = options or ReadOptions()
    name = str(path)
    chunks = HashedChunks(path, count_lines=False)
    stream = iter(chunks)
    header = _Header()
    start: tuple[bytes, int] | None = None
    for chunk, _ in stream:
        first = header.last_line + 1
        if first == 1:
            if b"\x00" in chunk[:65536]:
                raise LogFormatError(
                    "expected an Exc_handler text log, found binary data (NUL bytes)",
                    path=name,
                    line=1,
                )
            chunk = chunk.removeprefix(_BOM)  # written by some Windows editors
        pos = header.consume(name, chunk, first)
        if pos is not None:
            start = (chunk[pos:], header.last_line + 1)
            break
    if start is None:
        if chunks.size == 0:
            raise LogFormatError(
                "empty file: expected an Exc_handler text log "
                "('%' header, then data lines)",
                path=name,
            )
        raise LogFormatError(
            "header only, no data lines: expected lines of whitespace-separated "
            "numbers "
            "after the '%' header",
            path=name,
            line=header.last_line or None,
        )
    _first_data_check(name, *start)
    layout, notes = _layout(header, name)
    data, first_data = start
    capacity = 16
    if data:
        try:
            size = os.path.getsize(path)
        except OSError:
            size = len(data)
        # bytes per line in the first chunk; a data line has at least 2 per field
        per_line = max(len(data) / max(data.count(b"\n"), 1), 2.0 * layout.ncol)
        capacity = int(size / per_line * 1.05) + 16
    sink = _Sink(layout, capacity)
    convert = _Converter.of(layout, robot)
    observer = ROWS_OBSERVER.get()  # surfid ingest: session chunks made meanwhile
    if observer is not None:
        observer.start(header.meta, tuple(layout.groups))
    tracker = BadLineTracker(name, options.skip_bad_lines)
    if header.get("columns") is None:
        tracker.hint += (
            "; without a '% columns:' header the 31 default columns are expected"
        )
    last_data = 0
    # line numbers in the chunk being consumed = relative numbers + offset
    offset = first_data - 1

    def consume(result: _Result) -> None:
        nonlocal last_data, offset
        columns, lines, bad, last, n_lines = result
        if offset:
            lines += offset
            bad = [replace(b, line=b.line + offset) for b in bad]
            last = None if last is None else last + offset
        tracker.feed(bad, last)
        sink.put(columns, lines, convert)
        if observer is not None:
            observer.feed({"t": sink.t, **sink.cols}, sink.n)
        if last is not None:
            last_data = last
        offset += n_lines

    stop_early = not options.skip_bad_lines
    workers = max(1, min(WORKERS, os.cpu_count() or 1))
    pool = ThreadPoolExecutor(max_workers=workers)
    try:
        queue: deque[Future[_Result]] = deque()
        data_chunks = itertools.chain([data], (c for c, _ in stream))
        del data, start  # the chain holds the first chunk until it is parsed
        for chunk in data_chunks:
            queue.append(pool.submit(_work, chunk, layout.ncol, stop_early))
            del chunk
            while len(queue) > workers:
                consume(queue.popleft().result())
        while queue:
            consume(queue.popleft().result())
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    notes = [*header.finish(name), *notes, *tracker.finish()]
    if sink.n == 0:
        if tracker.dropped is not None:  # the only data line was broken
            raise tracker.dropped.error(name, "no other data line")
        raise LogFormatError(
            "no data lines: every data line was skipped (skip_bad_lines)", path=name
        )
    if (
        not chunks.ends_with_newline
        and last_data
        and not any(n.line == last_data for n in notes)
    ):
        notes.append(
            Note(
                kind="warning",
                message=(
                    f"{name}:{last_data}: the file does not end with a newline; "
                    "the last "
                    "line may have been cut (it was read as complete)"
                ),
                line=last_data,
            )
        )
    robot_name = (header.get("robot") or (robot.name, 0))[0]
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
    period = None
    h = header.get("h")
    if h is not None:
        try:
            period = float(h[0])
        except ValueError:
            notes.append(
                Note(
                    kind="warning",
                    message=(
                        f"{name}:{h[1]}: h: expected a number [s], got "
                        f"{snippet(h[0])}; "
                        "ignored"
                    ),
                    line=h[1],
                )
            )
    return build_logs(
        t=sink.t[: sink.n],
        q=sink.get("q"),
        wrench=sink.get("wrench"),
        q_ref=sink.get("q_ref"),
        qd=sink.get("qd"),
        tau=sink.get("tau"),
        loc=Locator(name, sink.lines[: sink.n]),
        options=options,
        declared_period=period,
        provenance={
            "source": name,
            "source_sha256": chunks.sha256,
            "format": NAME,
            "robot": robot_name,
        },
        meta=header.meta,
        notes=notes,
        robot=robot,
    )


def write(log: ProbeLog, path: str | os.PathLike[str], robot: RobotModel) -> None:
    """Write ``log`` as an Exc_handler text log (:func:`surfid.io.exc_write.write`)."""
    from surfid.io.exc_write import write as _write

    _write(log, path, robot)


# The names defined here before the split (surfid.io.exc.X keeps working).
from surfid.io.exc_chunks import (  # noqa: E402, F401
    _NA_VALUES,
    _anonymous,
    _arrow_column,
    _arrow_options,
    _data_lines,
    apply_map,
)
