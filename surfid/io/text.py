"""Line-numbered reading and atomic writing shared by the log formats.

Here live the pieces every text reader needs and none should write twice:
:class:`HashedChunks` streams a file in chunks of whole lines while hashing
every byte (so a log never has to fit in memory, and ``source_sha256`` costs
no second pass), :class:`BadLine` and :class:`BadLineTracker` implement the
defect table's rules for broken data lines (a line cut short at the very end
is dropped with a ``"repair"`` note, any other bad line raises or, with
``skip_bad_lines``, is skipped and counted). Writers write atomically with
:func:`surfid._files.atomic_writer` (temporary file, fsync,
:func:`os.replace`) and hash files with :func:`surfid._files.file_sha256`.
See ``docs/formats/adding-a-reader.md``.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import BinaryIO

import numpy as np
from numpy.typing import NDArray

from surfid.errors import LogFormatError
from surfid.io.records import Note

CHUNK_BYTES = 1 << 22
"""Bytes read per chunk [B] (4 MiB): large enough that the per-chunk overhead
of the parsers does not count, small enough that a chunk and its parsed
columns stay in the CPU caches (measured: 10 % less CPU than 16 MiB) and a few
chunks in flight cost little memory."""

MAX_LINE_BYTES = 1 << 26
"""A "line" longer than this (64 MiB) means the file is not a text log."""

SNIPPET_CHARS = 80
"""Characters of an offending line (or value) quoted in error messages: a
10 MB line is quoted by its first 80 characters, never whole."""

HEADER_FALLBACK = "latin-1"
"""Encoding of header text that is not UTF-8 (ISO 8859-1, which decodes every
byte): old lab PCs typed operator names such as "Pålsjö" in it. Data lines
are numbers and need no decoding."""


def open_binary(path: str | os.PathLike[str]) -> BinaryIO:
    """Open ``path`` for binary reading, turning OS errors into :class:`LogFormatError`.

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    file : binary file object

    Raises
    ------
    LogFormatError
        The file does not exist, is a directory or cannot be read.
    """
    try:
        return open(path, "rb")  # the caller closes it
    except OSError as err:
        reason = err.strerror or type(err).__name__
        raise LogFormatError(f"cannot read the file: {reason}", path=path) from err


class HashedChunks:
    """Iterate over a file in chunks of whole lines, hashing every byte.

    Iterating yields ``(chunk, first_line)``: ``chunk`` is a :class:`bytes`
    holding whole lines (each ending in ``b"\\n"``, except possibly the very
    last chunk of a file without a final newline) and ``first_line`` is the
    1-based number of its first line. After the iteration :attr:`sha256`
    holds the hex digest of the file and :attr:`ends_with_newline` tells
    whether the last line was terminated.

    Parameters
    ----------
    path : path-like
        The file.
    chunk_bytes : int, optional
        Bytes read at a time [B]; default :data:`CHUNK_BYTES`.
    count_lines : bool
        Count the lines to give ``first_line``; with ``False`` every chunk
        gets ``first_line = 1`` and the caller counts (e.g. on a worker
        thread).

    Raises
    ------
    LogFormatError
        The file cannot be read, or a line is longer than
        :data:`MAX_LINE_BYTES` (binary data, not a text log).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "x.txt"
    >>> _ = p.write_bytes(b"a\\nb\\nc")
    >>> chunks = HashedChunks(p, chunk_bytes=2)
    >>> [(c, line) for c, line in chunks]
    [(b'a\\n', 1), (b'b\\n', 2), (b'c', 3)]
    >>> chunks.ends_with_newline, chunks.size
    (False, 5)
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        chunk_bytes: int | None = None,
        *,
        count_lines: bool = True,
    ):
        self.path = path
        self.chunk_bytes = CHUNK_BYTES if chunk_bytes is None else int(chunk_bytes)
        self.count_lines = count_lines
        self.sha256 = ""
        self.size = 0
        self.ends_with_newline = True

    def __iter__(self) -> Iterator[tuple[bytes, int]]:
        h = hashlib.sha256()
        line = 1
        with open_binary(self.path) as f:
            while True:
                try:
                    block = f.read(self.chunk_bytes)
                    if block and not block.endswith(b"\n"):
                        # complete the last line (one copy, not two)
                        tail = f.readline(MAX_LINE_BYTES + 1)
                        if len(tail) > MAX_LINE_BYTES:
                            raise LogFormatError(
                                f"line longer than {MAX_LINE_BYTES >> 20} MiB: "
                                "expected a text log, found binary data",
                                path=self.path,
                                line=line + block.count(b"\n"),
                            )
                        block += tail
                except OSError as err:
                    raise LogFormatError(
                        f"cannot read the file: {err.strerror or err}", path=self.path
                    ) from err
                if not block:
                    break
                h.update(block)
                self.size += len(block)
                self.ends_with_newline = block.endswith(b"\n")
                if not self.ends_with_newline:
                    self.sha256 = h.hexdigest()
                yield block, line
                if self.count_lines:
                    line += block.count(b"\n")
        self.sha256 = h.hexdigest()


def iter_lines(chunk: bytes, first_line: int) -> Iterator[tuple[int, bytes]]:
    """The lines of a chunk with their 1-based numbers (newline removed).

    Parameters
    ----------
    chunk : bytes
        Whole lines, as yielded by :class:`HashedChunks`.
    first_line : int
        Number of the first line.

    Examples
    --------
    >>> list(iter_lines(b"x\\r\\ny\\n", 7))
    [(7, b'x\\r'), (8, b'y')]
    """
    parts = chunk.split(b"\n")
    if parts and parts[-1] == b"":
        parts.pop()
    return zip(range(first_line, first_line + len(parts)), parts, strict=True)


def shorten(text: bytes | str, limit: int = SNIPPET_CHARS) -> str:
    r"""``text`` stripped and cut to ``limit`` characters (then ``" ..."``).

    The one helper every reader uses to put file content into a message.
    Bytes that are not UTF-8 are shown as ``\xNN`` escapes; only the first
    ``4 * limit`` bytes are ever decoded, so a 10 MB line costs nothing.

    Examples
    --------
    >>> shorten("x" * 100, 5)
    'xxxxx ...'
    """
    if isinstance(text, bytes):
        text = text[: 4 * limit + 8].decode("utf-8", errors="backslashreplace")
    elif len(text) > 4 * limit + 8:
        text = text[: 4 * limit + 8]
    text = text.strip()
    if len(text) > limit:
        text = text[:limit] + " ..."
    return text


def snippet(line: bytes | str, limit: int = SNIPPET_CHARS) -> str:
    r"""A short, printable quotation of a line (or a value) for an error message.

    At most :data:`SNIPPET_CHARS` characters are quoted (see :func:`shorten`).

    Examples
    --------
    >>> print(snippet(b"0.1 0.2 \xff\r"))
    '0.1 0.2 \\xff'
    >>> len(snippet(b"1 " * 5_000_000)) < 100
    True
    """
    return repr(shorten(line, limit))


def decode_header(raw: bytes) -> tuple[str, bool]:
    """Header text as a string: UTF-8, else :data:`HEADER_FALLBACK` (Latin-1).

    Returns the text and whether the fallback was used (the readers record
    that in a note naming the lines).

    Examples
    --------
    >>> decode_header("Pålsjö".encode("latin-1"))
    ('Pålsjö', True)
    >>> decode_header("Pålsjö".encode("utf-8"))
    ('Pålsjö', False)
    """
    try:
        return raw.decode("utf-8"), False
    except UnicodeDecodeError:
        return raw.decode(HEADER_FALLBACK), True


def fallback_note(path: str, lines: list[int]) -> Note | None:
    """The ``info`` note for header lines decoded with the fallback, or ``None``."""
    if not lines:
        return None
    return Note(
        kind="info",
        message=(
            f"{path}: {len(lines)} header line(s) not valid UTF-8, decoded as "
            f"{HEADER_FALLBACK} (ISO 8859-1), at line(s) {list_lines(lines)}"
        ),
        line=lines[0],
        count=len(lines),
    )


def parse_float(token: bytes) -> float:
    """One number as the lab writes it; ``NaN``/``Inf`` in any case are allowed.

    Raises ``ValueError`` for anything else, including the digit separators
    (``1_000``) that Python's :func:`float` would accept but the lab does not
    write.

    Examples
    --------
    >>> parse_float(b"-1.5e3"), parse_float(b"NaN") != parse_float(b"NaN")
    (-1500.0, True)
    """
    if b"_" in token:
        raise ValueError(f"not a number: {token!r}")
    return float(token)


def format_floats(values: NDArray[np.float64]) -> list[str]:
    """Shortest round-trip text of each value; non-finite ones as MATLAB spells them.

    Parameters
    ----------
    values : ndarray, shape (k,)

    Examples
    --------
    >>> format_floats(np.array([0.005, np.nan, -np.inf, 3.0]))
    ['0.005', 'NaN', '-Inf', '3.0']
    """
    out = []
    for v in values.tolist():
        if v != v:
            out.append("NaN")
        elif v in (float("inf"), float("-inf")):
            out.append("Inf" if v > 0 else "-Inf")
        else:
            out.append(repr(v))
    return out


def format_rows(
    rows: NDArray[np.float64], prefix: str = "", chunk: int = 20000
) -> Iterator[str]:
    """Text of a table, one line per row, values separated by single spaces.

    Values are written with the shortest text that reads back to the same
    float (Python's ``repr``), so reading the file gives the bits that were
    written. Deterministic: the same array always gives the same text.

    Parameters
    ----------
    rows : ndarray, shape (n, k)
    prefix : str
        Written at the start of every line (e.g. ``"joints "``).
    chunk : int
        Rows formatted per yielded string.

    Yields
    ------
    text : str
        Lines for up to ``chunk`` rows, each ending in ``"\\n"``.

    Examples
    --------
    >>> "".join(format_rows(np.array([[0.0, 1.5], [0.005, np.nan]])))
    '0.0 1.5\\n0.005 NaN\\n'
    """
    n, k = rows.shape
    fmt = prefix + " ".join(["%r"] * k) + "\n"
    for start in range(0, n, chunk):
        block = rows[start : start + chunk]
        if np.isfinite(block).all():
            yield "".join([fmt % tuple(r) for r in block.tolist()])
        else:
            yield "".join(prefix + " ".join(format_floats(r)) + "\n" for r in block)


@dataclass(frozen=True, slots=True)
class BadLine:
    """A data line that could not be parsed.

    Attributes
    ----------
    line : int
        1-based line number.
    problem : str
        What was expected and what was found, e.g.
        ``"expected 31 fields, got 12"``.
    text : bytes
        The line itself (for the snippet).
    cut_short : bool
        The line looks like a record whose end is missing (too few fields,
        or only its last number incomplete): if it is the last data line of
        the file, the logger was stopped mid-write.
    """

    line: int
    problem: str
    text: bytes
    cut_short: bool

    def error(self, path: str | os.PathLike[str], hint: str = "") -> LogFormatError:
        """The :class:`LogFormatError` reporting this line."""
        msg = f"{self.problem}: {snippet(self.text)}"
        if hint:
            msg += f" ({hint})"
        return LogFormatError(msg, path=path, line=self.line)


def check_fields(
    tokens: list[bytes], expected: int, line: int, text: bytes
) -> tuple[list[float] | None, BadLine | None]:
    """Parse ``tokens`` as ``expected`` numbers, or describe why not.

    Returns ``(values, None)`` or ``(None, bad)``.

    Examples
    --------
    >>> check_fields([b"1", b"2"], 2, 5, b"1 2")
    ([1.0, 2.0], None)
    >>> check_fields([b"1"], 2, 5, b"1")[1].problem
    'expected 2 fields, got 1'
    """
    if len(tokens) != expected:
        return None, BadLine(
            line,
            f"expected {expected} fields, got {len(tokens)}",
            text,
            cut_short=len(tokens) < expected,
        )
    values = []
    for k, tok in enumerate(tokens):
        try:
            values.append(parse_float(tok))
        except ValueError:
            return None, BadLine(
                line,
                f"expected {expected} numbers, field {k + 1} is {snippet(tok)}",
                text,
                cut_short=k == expected - 1,
            )
    return values, None


@dataclass
class BadLineTracker:
    """Applies the defect table to bad data lines met while reading in order.

    Feed it the bad lines of each batch of data lines (in line order) with
    the number of the batch's last data line. A bad line followed by any
    other data line is in the middle of the file: it raises
    :class:`LogFormatError`, or with ``skip`` is counted and skipped. The bad
    line that turns out to be the file's last data line is dropped with a
    ``"repair"`` note when it was cut short (the logger stopped mid-write).

    Parameters
    ----------
    path : str
        The file, for messages.
    skip : bool
        ``ReadOptions.skip_bad_lines``.
    hint : str
        Appended to the error message (how to skip such lines).
    """

    path: str
    skip: bool
    hint: str = "pass skip_bad_lines=True (--skip-bad-lines) to skip such lines"
    pending: BadLine | None = None
    skipped: list[BadLine] = field(default_factory=list)
    dropped: BadLine | None = None

    def feed(self, bad: list[BadLine], last_data_line: int | None) -> None:
        """Record a batch's bad lines; ``last_data_line`` is its last data line."""
        for b in bad:
            self._push(b)
        if (
            self.pending is not None
            and last_data_line is not None
            and last_data_line > self.pending.line
        ):
            self._flush()

    def _push(self, bad: BadLine) -> None:
        if self.pending is not None:
            self._flush()
        self.pending = bad

    def _flush(self) -> None:
        bad, self.pending = self.pending, None
        if bad is None:
            return
        if not self.skip:
            raise bad.error(self.path, self.hint)
        self.skipped.append(bad)

    def finish(self) -> list[Note]:
        """Close the file: the notes for the dropped last line and skipped lines."""
        notes = []
        last = self.pending
        if last is not None and last.cut_short:
            self.pending = None
            self.dropped = last
            notes.append(
                Note(
                    kind="repair",
                    message=(
                        f"{self.path}:{last.line}: dropped the last data line, "
                        "cut short "
                        f"({last.problem}): {snippet(last.text)}; the logger was "
                        "probably stopped mid-write"
                    ),
                    line=last.line,
                )
            )
        else:
            self._flush()
        if self.skipped:
            lines = [b.line for b in self.skipped]
            notes.append(
                Note(
                    kind="skip",
                    message=(
                        f"{self.path}: skipped {len(lines)} bad data line(s) "
                        f"(skip_bad_lines) at line(s) {list_lines(lines)}; first: "
                        f"{self.skipped[0].problem}"
                    ),
                    line=lines[0],
                    count=len(lines),
                )
            )
        return notes


def list_lines(lines: list[int] | NDArray[np.int64], limit: int = 10) -> str:
    """``"3, 7, 12"``, shortened to the first ``limit`` with a count of the rest.

    Examples
    --------
    >>> list_lines([1, 2, 3, 4], limit=2)
    '1, 2 and 2 more'
    """
    items = [str(int(x)) for x in list(lines)[:limit]]
    text = ", ".join(items)
    if len(lines) > limit:
        text += f" and {len(lines) - limit} more"
    return text
