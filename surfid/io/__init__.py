"""Reading and writing the lab's logs: one module per format, one registry.

:data:`READERS` maps each format name to the module implementing it (see
:mod:`surfid.io.base` for the interface); modules are imported only when
used, and entries whose module is not installed are skipped.
:func:`read_log` picks the reader by content (:func:`detect_format`) unless a
format is given and returns one :class:`~surfid.io.records.ProbeLog` per run, in
SI units; :func:`write_log` writes a log back in a lab format. The formats
are described in ``docs/formats/``.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import stat
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

from surfid.errors import SurfidError, UnknownFormatError, name_input

if TYPE_CHECKING:
    from surfid.io.base import ReadOptions
    from surfid.io.records import ProbeLog
    from surfid.robot.model import RobotModel

READERS: dict[str, str] = {
    "session": "surfid.io.session_file",
    "mcap": "surfid.io.ros2",
    "mat": "surfid.io.mat",
    "plog": "surfid.io.plog",
    "exc": "surfid.io.exc",
}
"""Format name -> module, in sniffing order (surfid sessions before plain MCAP)."""

WRITERS: dict[str, str] = dict(READERS)
"""Format name -> module for writing (used if the module defines ``write``)."""

SNIFF_BYTES = 1 << 16
"""Bytes of a file given to the ``sniff`` functions (64 KiB)."""

DESCRIPTIONS: dict[str, str] = {
    "session": "surfid session file (MCAP written by surfid)",
    "mcap": "ROS 2 bag (MCAP file or bag directory with metadata.yaml)",
    "mat": "Exc_handler MATLAB file (MAT-file v5)",
    "plog": "Palsjo log (#PALSJO header, '#signal' lines)",
    "exc": "Exc_handler text log ('%' header, lines of numbers)",
}


def _exists(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def available_formats() -> tuple[str, ...]:
    """Names of the formats whose reader module is installed, in sniffing order.

    Examples
    --------
    >>> {"exc", "mat", "plog"} <= set(available_formats())
    True
    """
    return tuple(name for name, mod in READERS.items() if _exists(mod))


def _expected() -> str:
    parts = []
    for name in available_formats():
        desc = DESCRIPTIONS.get(name, name)
        parts.append(f"{name} ({desc})")
    return "; ".join(parts)


def get_reader(name: str) -> ModuleType:
    """The reader module of format ``name``.

    Raises
    ------
    UnknownFormatError
        ``name`` is not a known format, or its module is not installed.
    """
    module = READERS.get(name)
    if module is None or not _exists(module):
        raise UnknownFormatError(
            f"unknown log format {name!r}: expected one of "
            f"{', '.join(available_formats())}"
        )
    return importlib.import_module(module)


def check_input(path: str | os.PathLike[str]) -> Path:
    """Refuse, before opening it, anything that is not a regular file or a folder.

    Reading a named pipe, a socket or a device would block or never end, so
    only regular files (and folders, for ROS 2 bags) are read. Symbolic links
    are followed. Nothing is opened: the check is one :func:`os.stat`.

    Parameters
    ----------
    path : path-like
        The input named by the user.

    Returns
    -------
    path : Path

    Raises
    ------
    UnknownFormatError
        ``path`` does not exist, cannot be examined, or is not a regular
        file or a folder; the message names it and says what it is.

    Examples
    --------
    >>> import os, tempfile, pathlib
    >>> fifo = pathlib.Path(tempfile.mkdtemp()) / "pipe.txt"
    >>> os.mkfifo(fifo)
    >>> try:
    ...     check_input(fifo)
    ... except UnknownFormatError as err:
    ...     print(str(err).split(": ")[1])
    is a named pipe (FIFO), not a regular file
    """
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as err:
        raise UnknownFormatError(
            f"{p}: cannot read the file ({err.strerror or type(err).__name__}); "
            f"expected a log in one of: {_expected()}"
        ) from err
    if stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode):
        return p
    from surfid._files import file_type

    raise UnknownFormatError(
        f"{p}: is a {file_type(st)}, not a regular file: expected a log file or "
        "a ROS 2 bag folder"
    )


def _extension_matches(module: ModuleType, path: Path) -> bool:
    lowered = path.name.lower()
    return any(
        lowered.endswith(ext.lower()) for ext in getattr(module, "EXTENSIONS", ())
    )


def detect_format(path: str | os.PathLike[str]) -> str:
    """The format of a log, from its content; the extension only breaks ties.

    Each available reader's ``sniff`` sees the first 64 KiB (nothing, for a
    directory). If several claim the file, the first whose extensions match
    the file name wins, else the first in :data:`READERS` order.

    Parameters
    ----------
    path : path-like
        A file or a ROS 2 bag directory.

    Returns
    -------
    name : str
        A key of :data:`READERS`.

    Raises
    ------
    UnknownFormatError
        The file does not exist, is not a regular file or a folder (a named
        pipe, a device: refused before it is opened, see
        :func:`check_input`), is empty, or no reader recognises it; the
        message names the file, what was found and the formats expected.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "run.dat"
    >>> _ = p.write_text("% Exc_handler log\\n0.0 1.0 2.0\\n")
    >>> detect_format(p)
    'exc'
    """
    p = check_input(path)
    if p.is_dir():
        head = b""
        found = "a directory"
    else:
        try:
            with open(p, "rb") as f:
                head = f.read(SNIFF_BYTES)
        except OSError as err:
            raise UnknownFormatError(
                f"{p}: cannot read the file ({err.strerror or type(err).__name__}); "
                f"expected a log in one of: {_expected()}"
            ) from err
        if not head:
            found = "an empty file"
        elif b"\x00" in head[:4096] or _mostly_binary(head):
            found = f"binary data starting {head[:16]!r}"
        else:
            first = head.split(b"\n", 1)[0].decode("utf-8", errors="replace").strip()
            found = f"text starting {first[:60]!r}"
    claims = []
    for name in available_formats():
        module = importlib.import_module(READERS[name])
        try:
            if module.sniff(head, p):
                claims.append((name, module))
        except Exception:  # a broken sniffer must not hide the other formats
            continue
    if not claims:
        raise UnknownFormatError(
            f"{p}: not a recognised log, found {found}; expected one of: {_expected()}"
        )
    for name, module in claims:
        if _extension_matches(module, p):
            return name
    return claims[0][0]


def _mostly_binary(head: bytes) -> bool:
    sample = head[:4096]
    text = sum(32 <= b < 127 or b in (9, 10, 13) for b in sample)
    return text < 0.9 * len(sample)


def _as_robot(robot: RobotModel | str) -> RobotModel:
    if isinstance(robot, str):
        from surfid.robot import load_robot

        return load_robot(robot)
    return robot


def read_log(
    path: str | os.PathLike[str],
    robot: RobotModel | str,
    *,
    format: str | None = None,
    options: ReadOptions | None = None,
) -> list[ProbeLog]:
    """Read a lab log into one :class:`~surfid.io.records.ProbeLog` per run, in SI.

    Parameters
    ----------
    path : path-like
        A log file (or ROS 2 bag directory).
    robot : RobotModel or str
        The work cell (or the name/path for :func:`surfid.robot.load_robot`):
        gear ratios, coupling and sensor axes for the conversion to SI.
    format : str, optional
        A key of :data:`READERS`; detected from the content if omitted.
    options : ReadOptions, optional
        Defect handling; the defaults raise on every defect that cannot be
        repaired without asking.

    Returns
    -------
    logs : list of ProbeLog

    Raises
    ------
    UnknownFormatError
        Unknown ``format``, content no reader recognises, or an input that
        is not a regular file or a folder (:func:`check_input`).
    LogFormatError
        The file does not follow its format; names the file and line.
        Every error raised while reading names ``path``
        (:func:`surfid.errors.name_input`).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "run.txt"
    >>> _ = p.write_text("% columns: t q1 q2 q3 q4 q5 q6 fx fy fz mx my mz\\n"
    ...                  "0 0 0 0 141.3717 125.6637 -125.6637 0 0 -4 0 0 0\\n"
    ...                  "0.005 0 0 0 141.3717 125.6637 -125.6637 0 0 -4 0 0 0\\n")
    >>> [log] = read_log(p, "irb2000")
    >>> log.format, log.n, log.wrench[0, 2]
    ('exc', 2, np.float64(-4.0))
    """
    from surfid.io.base import ReadOptions

    options = options or ReadOptions()
    p = check_input(path)
    name = format or detect_format(p)
    module = get_reader(name)
    try:
        return list(module.read(p, _as_robot(robot), options))
    except SurfidError as err:
        raise name_input(err, p) from None


def write_log(
    log: ProbeLog,
    path: str | os.PathLike[str],
    robot: RobotModel | str,
    *,
    format: str | None = None,
    **kwargs: Any,
) -> None:
    """Write ``log`` in a lab format (the inverse of reading it).

    Parameters
    ----------
    log : ProbeLog
        In SI.
    path : path-like
        Destination, written atomically.
    robot : RobotModel or str
        For the conversion to motor radians and raw sensor axes.
    format : str, optional
        A key of :data:`WRITERS`; from the file extension if omitted.
    **kwargs
        Passed to the format's ``write`` (e.g. ``force_t``, ``force_raw`` for
        ``"plog"``).

    Raises
    ------
    UnknownFormatError
        Unknown format, no writer for it, or an extension no writer claims.
    """
    p = Path(path)
    if format is None:
        for name, mod in WRITERS.items():
            if not _exists(mod):
                continue
            module = importlib.import_module(mod)
            if hasattr(module, "write") and _extension_matches(module, p):
                format = name
                break
        else:
            raise UnknownFormatError(
                f"{p}: cannot tell the format from the file name; pass format= one of "
                f"{', '.join(n for n in WRITERS if _exists(WRITERS[n]))}"
            )
    mod = WRITERS.get(format)
    if mod is None or not _exists(mod):
        raise UnknownFormatError(
            f"unknown log format {format!r} for writing: expected one of "
            f"{', '.join(n for n in WRITERS if _exists(WRITERS[n]))}"
        )
    module = importlib.import_module(mod)
    if not hasattr(module, "write"):
        raise UnknownFormatError(f"format {format!r} can be read but not written")
    module.write(log, p, _as_robot(robot), **kwargs)


__all__ = [
    "READERS",
    "WRITERS",
    "available_formats",
    "check_input",
    "detect_format",
    "get_reader",
    "read_log",
    "write_log",
]
