"""The reader interface shared by every log format.

Each format lives in its own module of :mod:`surfid.io` and exposes

- ``NAME``: the format name used by ``--format`` (e.g. ``"exc"``),
- ``EXTENSIONS``: file name endings it usually has (e.g. ``(".txt", ".log")``),
- ``sniff(head: bytes, path: Path) -> bool``: whether the first bytes (up to
  64 KiB) or the path (a bag directory) look like this format,
- ``read(path: Path, robot: RobotModel, options: ReadOptions) -> list[ProbeLog]``:
  one :class:`~surfid.io.records.ProbeLog` per run in the file, in SI units with
  every repair, skip and doubt recorded as a :class:`~surfid.io.records.Note`,
- optionally ``write(log: ProbeLog, path: Path, robot: RobotModel) -> None``,
  the inverse of ``read`` (the simulator writes through it).

A reader that parses in chunks may feed the rows it has converted to
:data:`ROWS_OBSERVER` (``start(meta, fields)`` once, ``feed(arrays, n)`` after
each chunk): ``surfid ingest`` builds the session's chunks meanwhile
(:mod:`surfid.io.session_stream`). Feeding changes nothing of the reading.

:class:`LogReader` states this as a Protocol. Readers raise
:class:`~surfid.errors.LogFormatError` naming the file and line.
"""

from __future__ import annotations

import contextvars
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

from surfid.io.records import ProbeLog
from surfid.robot.model import RobotModel

TimeRepair = Literal["error", "split", "repair"]

ROWS_OBSERVER: contextvars.ContextVar = contextvars.ContextVar("surfid_rows_observer",
                                                              default=None)
"""Who wants the rows a reader converts while it reads (see the module docstring)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ReadOptions:
    """Options every reader honours.

    Attributes
    ----------
    skip_bad_lines : bool
        Skip (and count, in the notes) data lines with the wrong number of
        fields instead of raising.
    time_repair : {"error", "split", "repair"}
        Non-monotonic or duplicated time stamps: raise (default); ``"split"``
        into runs where time restarts; ``"repair"`` drops samples whose stamp
        does not increase. Always reported in the notes.
    split_runs : bool
        Split concatenated runs (time restarting at 0) into separate
        sessions instead of raising.
    strict : bool
        Refuse an MCAP file cut short (no summary or footer) with an error
        naming the byte offset where it stops being readable, instead of
        recovering its complete messages with a warning note.
    """

    skip_bad_lines: bool = False
    time_repair: TimeRepair = "error"
    split_runs: bool = False
    strict: bool = False


@runtime_checkable
class LogReader(Protocol):
    """What a reader module provides (see the module docstring)."""

    NAME: str
    EXTENSIONS: tuple[str, ...]

    def sniff(self, head: bytes, path: Path) -> bool: ...

    def read(self, path: Path, robot: RobotModel, options: ReadOptions) -> list[ProbeLog]: ...
