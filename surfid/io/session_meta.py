"""A session file's metadata without its samples: :func:`read_session_meta`.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path
from types import MappingProxyType

from surfid.errors import LogFormatError
from surfid.io.mcap_records import (
    MAGIC,
    _string,
    _string_map,
    header_library,
)
from surfid.io.session_schema import (  # the names defined here before the split
    FORMAT_VERSION,
    LIBRARY_PREFIX,
    SessionMeta,
)
from surfid.io.text import snippet

META_SCAN_LIMIT = 1 << 26
"""Bytes of records :func:`read_session_meta` reads before giving up (64 MiB)."""


def read_session_meta(path: str | os.PathLike[str]) -> SessionMeta:
    """The metadata of a session file, without reading its samples.

    The writer puts the metadata records before the first chunk, so this
    reads the file's first records only (a few kilobytes, the robot's TOML
    and the notes), whatever the file's size, and works on a file cut short
    too. For the robot recorded at ingest (``surfid fit`` on a session).

    Returns
    -------
    meta : SessionMeta
        As :func:`read_session` gives it, except that ``topics`` and
        ``extra_topics`` are empty (they need the data) and ``joint_names``
        come from the ``robot`` metadata.

    Raises
    ------
    LogFormatError
        Not a surfid session file, a newer format, or no complete metadata
        before the first chunk; the message names the file and what was
        expected.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            md, library = _scan_metadata(f, path)
    except LogFormatError:
        raise
    except IsADirectoryError as err:
        raise LogFormatError("expected a session file, got a directory", path=path) from err
    except OSError as err:
        raise LogFormatError(f"cannot read the file: {err.strerror or err}", path=path) from err
    except (ValueError, struct.error, UnicodeDecodeError, KeyError, TypeError) as err:
        raise LogFormatError(
            f"damaged or not a surfid session file ({type(err).__name__}: {err})", path=path
        ) from err
    rob, src, sess = md["robot"], md["source"], md["session"]
    return SessionMeta(
        path=str(path),
        format_version=int(md["surfid"]["format_version"]),
        surfid_version=md["surfid"].get("surfid_version", ""),
        library=library,
        robot_name=rob.get("name", ""),
        robot_source=rob.get("source", ""),
        robot_toml=rob.get("toml", ""),
        joint_names=tuple(json.loads(rob.get("joint_names", "[]"))),
        time_origin_ns=int(sess["time_origin_ns"]),
        reader_options=MappingProxyType(json.loads(src.get("reader_options") or "{}")),
    )


def _scan_metadata(f, path: Path) -> tuple[dict[str, dict[str, str]], str]:
    """The metadata records before the first chunk, and the header's library."""
    head = f.read(4096)
    hl = header_library(head)
    if hl is None:
        raise LogFormatError(
            f"expected an MCAP session file (magic and header), found {head[:8]!r}", path=path
        )
    _, library = hl
    if not library.startswith(LIBRARY_PREFIX):
        raise LogFormatError(
            f"expected a surfid session file, found an MCAP file written by "
            f"{snippet(library)}",
            path=path,
        )
    f.seek(len(MAGIC))
    md: dict[str, dict[str, str]] = {}
    pos = len(MAGIC)
    while pos < META_SCAN_LIMIT:
        rec_head = f.read(9)
        if len(rec_head) < 9:
            break
        op, length = struct.unpack("<BQ", rec_head)
        if op in (6, 15, 2) or length > META_SCAN_LIMIT:  # chunk, data end, footer
            break
        if op == 12:
            body = f.read(length)
            if len(body) < length:
                break
            name, o = _string(body, 0)
            md[name] = _string_map(body, o)[0]
        else:
            f.seek(length, os.SEEK_CUR)
        pos += 9 + length
    for name in ("surfid", "session", "source", "robot"):
        if name not in md:
            raise LogFormatError(
                f"metadata record {name!r} missing before the first chunk", path=path
            )
    version = int(md["surfid"]["format_version"])
    if version > FORMAT_VERSION:
        raise LogFormatError(
            f"session format {version} is newer than this surfid reads "
            f"({FORMAT_VERSION}); update surfid",
            path=path,
        )
    return md, library
