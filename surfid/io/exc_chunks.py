"""Parsing the data lines of an Exc_handler log, chunk by chunk, into SI arrays.

The three parsers of a chunk (pyarrow's CSV reader for plain lines, pandas'
C parser for any other chunk, the careful line by line scan that names the
bad line), the conversion of the parsed file columns to SI
(:class:`_Converter`) and the preallocated output columns (:class:`_Sink`).
:mod:`surfid.io.exc` reads the header, dispatches the chunks to worker
threads and applies the checks.
"""

from __future__ import annotations

import functools
import io
import mmap
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from surfid.io.text import (
    BadLine,
    check_fields,
    iter_lines,
)
from surfid.robot.model import RobotModel

_NA_VALUES = ["NaN", "nan", "NAN", "-nan", "+nan", "-NaN", "+NaN"]


@dataclass(frozen=True)
class _Layout:
    """Which column of the data holds what."""

    ncol: int
    t: int
    groups: dict[str, NDArray[np.intp]]
    names: tuple[str, ...]


def apply_map(
    matrix: NDArray[np.float64],
    x: NDArray[np.float64],
    out: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """``x @ matrix.T`` for x (n, 6), without BLAS.

    Same result as :func:`~surfid.robot.joints_from_motors` with
    ``matrix = robot.drive.joint_from_motor``. A multi-threaded BLAS spends
    far more time synchronising its threads than computing on such skinny
    products (25x slower on a busy machine), so the readers sum the
    non-zero terms column by column, writing into ``out`` when given. Zero
    entries are skipped, so a NaN in one motor column only reaches the
    joints that motor drives (and the notes name the right columns).

    Examples
    --------
    >>> apply_map(np.diag([1.0, 2, 3, 4, 5, 6]), np.ones((1, 6))).tolist()
    [[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]]
    >>> apply_map(np.eye(6), np.array([[np.nan, 1, 1, 1, 1, 1]])).tolist()[0][1:]
    [1.0, 1.0, 1.0, 1.0, 1.0]
    """
    x = np.asarray(x, dtype=np.float64)
    if out is None:
        out = np.empty((x.shape[0], matrix.shape[0]))
    for i in range(matrix.shape[0]):
        col = out[:, i]
        terms = [
            (j, float(matrix[i, j])) for j in range(matrix.shape[1]) if matrix[i, j]
        ]
        if not terms:
            col[:] = 0.0
            continue
        (j0, c0), *rest = terms
        np.multiply(x[:, j0], c0, out=col)
        for j, c in rest:
            col += x[:, j] * c
    return out


@dataclass(frozen=True)
class _Converter:
    """Lab units to SI for one chunk, column by column, into the output arrays.

    Joint groups: ``q = joint_from_motor @ m``, evaluated with the non-zero
    entries of the matrix only (7 on the IRB-2000) straight from the parsed
    columns; the wrench: ``raw * raw_signs``; torques as they are. The
    results are written into the given destination rows, so a parsed chunk
    is read once and the output written once (no intermediate arrays).
    """

    layout: _Layout
    signs: NDArray[np.float64]
    terms: tuple[tuple[tuple[int, float], ...], ...]

    @classmethod
    def of(cls, layout: _Layout, robot: RobotModel) -> _Converter:
        m = np.array(robot.drive.joint_from_motor)
        terms = tuple(
            tuple((j, float(m[i, j])) for j in range(6) if m[i, j] != 0)
            for i in range(6)
        )
        return cls(layout, np.array(robot.sensor.raw_signs), terms)

    def __call__(
        self,
        columns: list[NDArray[np.float64]],
        t: NDArray[np.float64],
        out: dict[str, NDArray[np.float64]],
    ) -> None:
        """Convert ``columns`` (the parsed file columns) into ``t`` and ``out``."""
        t[:] = columns[self.layout.t]
        for group, idx in self.layout.groups.items():
            block = out[group]
            if group in ("q", "q_ref", "qd"):
                for i, terms in enumerate(self.terms):
                    col = block[:, i]
                    if not terms:
                        col[:] = 0.0
                        continue
                    (j0, c0), *rest = terms
                    np.multiply(columns[idx[j0]], c0, out=col)
                    for j, c in rest:
                        col += columns[idx[j]] * c
            elif group == "wrench":
                for k, i in enumerate(idx):
                    np.multiply(columns[i], self.signs[k], out=block[:, k])
            else:
                for k, i in enumerate(idx):
                    block[:, k] = columns[i]


def _anonymous(shape: tuple[int, ...], dtype: type = np.float64) -> NDArray:
    """An uninitialised array in its own anonymous memory map.

    Like :func:`numpy.empty`, but numpy's ``madvise(MADV_HUGEPAGE)`` on large
    arrays is skipped: on kernels that then compact memory on every page
    fault (``transparent_hugepage/defrag = madvise``, common on VMs) that
    advice made filling the output arrays four times slower. The pages are
    allocated up front (the capacity is an estimate of the rows, see
    :class:`_Sink`). The memory is returned when the array is
    garbage-collected.
    """
    count = int(np.prod(shape))
    size = max(count * np.dtype(dtype).itemsize, 1)
    if hasattr(mmap, "MAP_ANONYMOUS"):
        # private, and faulted in by one call (MAP_POPULATE where the OS has it):
        # cheaper than a page fault per 4 KiB while the chunks are converted
        flags = mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | getattr(mmap, "MAP_POPULATE", 0)
        buf = mmap.mmap(-1, size, flags=flags)
    else:  # pragma: no cover - Windows
        buf = mmap.mmap(-1, size)
    return np.frombuffer(buf, dtype=dtype, count=count).reshape(shape)


class _Sink:
    """Output columns in SI, preallocated and filled chunk by chunk.

    Converting each parsed chunk straight into the final arrays costs one
    pass over the numbers and no concatenation. The capacity is estimated
    from the file size and the lines of the first chunk (about 5 % more than
    the rows); the arrays grow if it is too small.
    """

    def __init__(self, layout: _Layout, capacity: int):
        self.n = 0
        self.capacity = max(int(capacity), 16)
        self.t = _anonymous((self.capacity,))
        self.lines = _anonymous((self.capacity,), np.int64)
        self.cols = {g: _anonymous((self.capacity, 6)) for g in layout.groups}

    def _grow(self, need: int) -> None:
        cap = max(need, int(self.capacity * 1.5))

        def grown(a: NDArray) -> NDArray:
            b = _anonymous((cap, *a.shape[1:]), a.dtype)
            b[: self.n] = a[: self.n]
            return b

        self.t, self.lines = grown(self.t), grown(self.lines)
        self.cols = {g: grown(a) for g, a in self.cols.items()}
        self.capacity = cap

    def put(
        self,
        columns: list[NDArray[np.float64]],
        lines: NDArray[np.int64],
        convert: _Converter,
    ) -> None:
        """Append one parsed chunk, converted to SI straight into the arrays."""
        r = lines.shape[0]
        a, b = self.n, self.n + r
        if b > self.capacity:
            self._grow(b)
        convert(columns, self.t[a:b], {g: out[a:b] for g, out in self.cols.items()})
        self.lines[a:b] = lines
        self.n = b

    def get(self, group: str) -> NDArray[np.float64] | None:
        a = self.cols.get(group)
        return None if a is None else a[: self.n]


def _data_lines(chunk: bytes, first: int) -> list[int]:
    """Numbers of the lines that pandas' C parser reads as data."""
    return [
        line for line, raw in iter_lines(chunk, first) if raw.split(b"%", 1)[0].strip()
    ]


@functools.cache
def _arrow_options(ncol: int):
    """pyarrow CSV options for ``ncol`` float64 columns separated by one space."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names = [f"c{i}" for i in range(ncol)]
    parse = pacsv.ParseOptions(
        delimiter=" ",
        quote_char=False,
        double_quote=False,
        escape_char=False,
        newlines_in_values=False,
        ignore_empty_lines=False,  # a blank line is then an error: line numbers hold
    )
    convert = pacsv.ConvertOptions(
        column_types=dict.fromkeys(names, pa.float64()),
        null_values=[],  # every field must be a number (NaN and Inf included)
        strings_can_be_null=False,
        quoted_strings_can_be_null=False,
    )
    return names, parse, convert


def _fast_arrow(
    chunk: bytes, ncol: int
) -> tuple[list[NDArray[np.float64]], int] | None:
    """Parse a chunk of plain lines with pyarrow's CSV reader; ``None`` if it cannot.

    Plain lines are ``ncol`` numbers separated by single spaces, without
    comments or blank lines: what Exc_handler writes. The reader splits on
    single spaces and demands exactly ``ncol`` float64 fields on every line,
    so a tab, a run of blanks, a leading or trailing blank (an empty field),
    a ``%`` comment, a blank line or a bad field makes it fail, and the chunk
    goes to the pandas path. Every number it accepts reads as :func:`float`
    reads it (correctly rounded; ``NaN``/``Inf`` in any case), except the
    ``nan(...)`` payload syntax, so chunks holding ``(`` are left to pandas;
    so are chunks with a CR that does not end a line (pyarrow would end the
    line there). So every line is one row: the row count is the line count.
    The whole chunk is one block (``block_size``), so each column comes out
    as one array, without a copy. Runs on the worker threads (the GIL is
    released while parsing).

    Returns the columns and the number of lines, or ``None``.
    """
    if not chunk or b"(" in chunk:
        return None
    if b"\r" in chunk and chunk.count(b"\r") != chunk.count(b"\r\n"):
        return None
    import pyarrow as pa
    import pyarrow.csv as pacsv

    names, parse, convert = _arrow_options(ncol)
    read = pacsv.ReadOptions(
        column_names=names, use_threads=False, block_size=len(chunk) + 1
    )
    try:
        table = pacsv.read_csv(
            pa.py_buffer(chunk),
            read_options=read,
            parse_options=parse,
            convert_options=convert,
        )
    except Exception:  # any complaint: the pandas path, then the careful scan
        return None
    if table.num_columns != ncol:
        return None
    columns = [_arrow_column(col) for col in table.columns]
    return columns, table.num_rows


def _arrow_column(col) -> NDArray[np.float64]:
    """A float64 column of a pyarrow table as a numpy array, without a copy.

    The values buffer is viewed directly: ``to_numpy`` would import pandas
    (about a second of start-up) to check for it. There are no nulls
    (``null_values=[]``), so the validity buffer is absent.
    """
    if col.num_chunks != 1:
        return np.concatenate([_arrow_column_chunk(c) for c in col.chunks])
    return _arrow_column_chunk(col.chunk(0))


def _arrow_column_chunk(arr) -> NDArray[np.float64]:
    if arr.null_count:  # pragma: no cover - null_values=[] gives no nulls
        raise ValueError("unexpected null in a pyarrow float64 column")
    data = arr.buffers()[1]
    if data is None:
        return np.zeros(0)
    return np.frombuffer(data, dtype=np.float64, count=len(arr), offset=arr.offset * 8)


def _fast(
    chunk: bytes, first: int, ncol: int, n_lines: int
) -> tuple[list[NDArray[np.float64]], NDArray[np.int64]] | None:
    """Parse a chunk with pandas' C parser; ``None`` if anything is off (rescan).

    Numbers are left to pandas' type inference (faster than forcing float64);
    a column that is not all numbers comes back as strings or booleans and
    sends the chunk to the careful scan. Short lines do too: with
    ``keep_default_na=False`` a missing field is an empty string, not NaN.
    """
    import pandas as pd

    try:
        df = pd.read_csv(
            io.BytesIO(chunk),
            sep=r"\s+",
            comment="%",
            header=None,
            quoting=3,
            keep_default_na=False,
            na_values=_NA_VALUES,
            engine="c",
        )
        if df.shape[1] != ncol or any(dt.kind not in "fiu" for dt in df.dtypes):
            return None
        # column by column: views of pandas' arrays, no (r, ncol) copy
        columns = [df[c].to_numpy(dtype=np.float64) for c in df.columns]
    except Exception:  # any complaint of the fast path: rescan line by line
        return None
    rows = df.shape[0]
    if rows == n_lines:
        return columns, np.arange(first, first + n_lines, dtype=np.int64)
    lines = _data_lines(chunk, first)
    if len(lines) != rows:
        return None
    return columns, np.array(lines, dtype=np.int64)


def _scan(
    chunk: bytes, first: int, ncol: int, stop_early: bool
) -> tuple[NDArray[np.float64], NDArray[np.int64], list[BadLine], int | None]:
    """Parse a chunk line by line; good rows, their lines, bad lines, last data line."""
    rows: list[list[float]] = []
    lines: list[int] = []
    bad: list[BadLine] = []
    last = None
    for line, raw in iter_lines(chunk, first):
        tokens = raw.split(b"%", 1)[0].split()
        if not tokens:
            continue
        if stop_early and bad:
            last = line  # a data line after a bad one: enough to report it
            break
        last = line
        values, problem = check_fields(tokens, ncol, line, raw)
        if problem is not None:
            bad.append(problem)
            continue
        rows.append(values)
        lines.append(line)
    arr = np.array(rows, dtype=np.float64).reshape(-1, ncol)
    return arr, np.array(lines, dtype=np.int64), bad, last


