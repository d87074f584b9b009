"""The canonical session file: one probing run as a ROS 2 MCAP file.

:func:`write_session` stores a :class:`~surfid.io.records.ProbeLog` as an MCAP
file with profile ``ros2`` (``ros2msg`` schemas, ``cdr`` messages only) that
Foxglove, PlotJuggler and the ``rosbags`` library open as it is;
:func:`read_session` reads it back, fast: the message layouts are fixed, so
each topic is gathered from the decompressed chunks with one vectorised numpy
operation per chunk instead of decoding message by message (with a per-message
``mcap_ros2`` fallback when a layout differs). A file cut short is recovered
up to its last complete sample, with a warning (``strict`` refuses it). Topics,
metadata records, the time origin and the validity encoding are documented in
``docs/session-file.md``. The record-level MCAP writing and reading machinery
is in the private :mod:`surfid.io.mcap_records`.

The module is also the ``"session"`` reader of :mod:`surfid.io` (``NAME``,
``EXTENSIONS``, :func:`sniff`, :func:`read`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import struct
import threading
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from surfid.errors import LogFormatError
from surfid.io.mcap_records import (
    _REC_HEAD,
    JOINT_STATE,
    MAGIC,
    WRENCH_STAMPED,
    ChunkReader,
    Salvage,
    _Mismatch,
    header_library,
    is_complete,
    salvage_mcap,
)
from surfid.io.records import Note, ProbeLog
from surfid.io.session_schema import (  # the names defined here before the split
    EXTENSIONS,
    FORMAT_VERSION,
    LIBRARY_PREFIX,
    NAME,
    SCHEMAS,
    TOPIC_JOINTS,
    TOPIC_REFERENCE,
    TOPIC_WRENCH,
    SessionMeta,
    WrenchSeries,
)
from surfid.io.session_write import (
    write_session,
)
from surfid.io.text import snippet
from surfid.robot.model import RobotModel

if TYPE_CHECKING:
    from surfid.io.base import ReadOptions

# ---------------------------------------------------------------------------
# Reading



def sniff(head: bytes, path: Path) -> bool:
    """True if ``head`` starts an MCAP file written by surfid's session writer."""
    hl = header_library(head)
    return hl is not None and hl[1].startswith(LIBRARY_PREFIX)


def read(path: Path, robot: RobotModel, options: ReadOptions) -> list[ProbeLog]:
    """Reader interface: the run of a session file (see :mod:`surfid.io.base`).

    The provenance (``source``, ``source_sha256``, ``format``, ``notes``)
    stays that of the original lab log; a Note names the session file.
    Joint columns are matched to ``robot.joint_names`` by name.
    """
    log, meta = read_session(path, strict=bool(getattr(options, "strict", False)))
    names = meta.joint_names
    if tuple(names) != tuple(robot.joint_names):
        if sorted(names) != sorted(robot.joint_names):
            raise LogFormatError(
                f"{TOPIC_JOINTS}: joint names {list(names)} do not match robot "
                f"{robot.name!r} ({list(robot.joint_names)})",
                path=path,
            )
        perm = [names.index(j) for j in robot.joint_names]
        log = dataclasses.replace(
            log,
            **{
                f: getattr(log, f)[:, perm]
                for f in ("q", "q_ref", "qd", "tau")
                if getattr(log, f) is not None
            },
        )
    notes = [
        Note(
            kind="info",
            message=(
                f"{path}: read from surfid session file (format {meta.format_version}, "
                f"written by surfid {meta.surfid_version})"
            ),
        )
    ]
    if robot.toml_text and meta.robot_toml and robot.toml_text != meta.robot_toml:
        notes.append(
            Note(
                kind="warning",
                message=(
                    f"{path}: ingested with another description of robot "
                    f"{meta.robot_name!r}; "
                    "the stored joint angles and wrench are used as they are"
                ),
            )
        )
    # the values are checked as every reader checks them (a damaged or foreign
    # session may hold NaN or absurd numbers in samples marked valid)
    from surfid.io.base import ReadOptions
    from surfid.io.runs import check_time, revalidate

    log = check_time(log.with_notes(*notes), options or ReadOptions(), str(path))
    return [revalidate(log, robot, str(path))]


def read_session(
    path: str | os.PathLike[str], *, strict: bool = False
) -> tuple[ProbeLog, SessionMeta]:
    """Read a session file written by :func:`write_session`.

    A file cut short (no summary or footer, e.g. a copy interrupted) is
    recovered up to its last complete sample, with a warning note naming the
    byte offset where it stops being readable and what was lost
    (``docs/session-file.md``, "Files cut short"), unless ``strict``.

    Parameters
    ----------
    path : path-like
    strict : bool
        Refuse a file cut short instead of recovering it.

    Returns
    -------
    log : ProbeLog
        Equal to the log that was written (times within 1 ns); its provenance
        is that of the original lab log. Of a file cut short: its first
        samples, equal to those of the complete file.
    meta : SessionMeta

    Raises
    ------
    LogFormatError
        The file is missing, not MCAP, not written by surfid, or damaged; or
        cut short and ``strict``, or cut before its first complete sample.
    """
    return _read_session(Path(path), fast=True, strict=strict)


def _read_session(
    path: Path, *, fast: bool, strict: bool = False
) -> tuple[ProbeLog, SessionMeta]:
    try:
        with open(path, "rb") as f, contextlib.redirect_stderr(io.StringIO()):
            return _SessionReader(f, path).read(fast=fast, strict=strict)
    except LogFormatError:
        raise
    except IsADirectoryError as err:
        raise LogFormatError(
            "expected a session file, got a directory", path=path
        ) from err
    except OSError as err:
        raise LogFormatError(
            f"cannot read the file: {err.strerror or err}", path=path
        ) from err
    except Exception as err:  # damaged bytes: decoders raise anything
        raise LogFormatError(
            f"damaged or not a surfid session file ({type(err).__name__}: {err})",
            path=path,
        ) from err


class _SessionReader(ChunkReader):
    def __init__(self, f, path: Path) -> None:
        self.f = f
        self.path = path
        self.size = os.fstat(f.fileno()).st_size
        self.lock = threading.Lock()

    def fail(self, message: str) -> LogFormatError:
        return LogFormatError(message, path=self.path)

    def _pread(self, length: int, offset: int) -> bytes:
        """Read ``length`` bytes at ``offset``; safe from several threads."""
        if hasattr(os, "pread"):
            return os.pread(self.f.fileno(), length, offset)
        with self.lock:  # pragma: no cover - platforms without pread (Windows)
            self.f.seek(offset)
            return self.f.read(length)

    def read(self, *, fast: bool, strict: bool = False) -> tuple[ProbeLog, SessionMeta]:
        from mcap.reader import SeekingReader

        head = self.f.read(4096)
        hl = header_library(head)
        if hl is None and head[:8] == MAGIC and len(head) == self.size:
            raise self.fail(
                f"file truncated: it ends at byte {self.size}, inside the MCAP header; "
                "nothing to recover"
            )
        if hl is None:
            raise self.fail(
                f"expected an MCAP session file (magic and header), found {head[:8]!r}"
            )
        profile, library = hl
        if not library.startswith(LIBRARY_PREFIX):
            raise self.fail(
                f"expected a surfid session file, found an MCAP file written by "
                f"{snippet(library)} (read it as a ROS 2 bag: --format mcap)"
            )
        if profile != "ros2":
            raise self.fail(f"expected MCAP profile 'ros2', got {snippet(profile)}")
        if not is_complete(self.f, self.size):
            return self._recover(fast=fast, strict=strict, library=library)
        self.f.seek(self.size - 37)
        tail = self.f.read(37)
        if tail[:9] != b"\x02\x14" + bytes(7) or tail[-8:] != MAGIC:
            raise self.fail("file truncated or damaged (no MCAP footer)")
        (summary_start,) = struct.unpack_from("<Q", tail, 9)
        if not 8 < summary_start < self.size - 37:
            raise self.fail("file has no summary section (not closed properly?)")
        self.f.seek(0)
        reader = SeekingReader(self.f, record_size_limit=self.size)
        summary = reader.get_summary()
        if summary is None:
            raise self.fail("file has no summary section (not closed properly?)")
        md = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for name in ("surfid", "session", "source", "robot", "meta", "notes"):
            if name not in md:
                raise self.fail(f"metadata record {name!r} missing")
        version = int(md["surfid"]["format_version"])
        if version > FORMAT_VERSION:
            raise self.fail(
                f"session format {version} is newer than this surfid reads "
                f"({FORMAT_VERSION}); update surfid"
            )
        by_topic = {}
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            by_topic[ch.topic] = (ch, schema.name if schema else "")
        fields, want = self._wanted(md, {t: k for t, (_, k) in by_topic.items()})
        chan = {by_topic[t][0].id: t for t in want}
        gathered: dict[str, dict[str, NDArray]] = {}
        slow = set(chan)
        if fast:
            gathered, slow = self._gather_fast(summary, chan, want)
        if slow:
            gathered.update(self._gather_slow([chan[c] for c in slow], want))
        counts = {}
        if summary.statistics is not None:
            counts = {
                by_topic_name: summary.statistics.channel_message_counts.get(ch.id, 0)
                for by_topic_name, (ch, _) in by_topic.items()
            }
        return self._assemble(md, gathered, fields, library, counts, fast_path=not slow)

    def _wanted(self, md, kinds: Mapping[str, str]) -> tuple[set[str], dict[str, str]]:
        """The log's fields and the topics to read (topic -> type), from the metadata."""
        for name in ("surfid", "session", "source", "robot", "meta", "notes"):
            if name not in md:
                raise self.fail(f"metadata record {name!r} missing")
        fields = set(filter(None, md["session"].get("fields", "").split(",")))
        want = {TOPIC_JOINTS: JOINT_STATE, TOPIC_WRENCH: WRENCH_STAMPED}
        if "q_ref" in fields:
            want[TOPIC_REFERENCE] = JOINT_STATE
        for topic, sname in kinds.items():
            if sname == WRENCH_STAMPED:
                want.setdefault(topic, WRENCH_STAMPED)
        for topic, kind in want.items():
            if kinds.get(topic) != kind:
                raise self.fail(f"topic {topic} ({kind}) missing")
        return fields, want

    # -- files cut short -------------------------------------------------------------

    def _recover(self, *, fast: bool, strict: bool, library: str):
        """Read a file without summary or footer up to its last complete sample."""
        if strict:
            sal = salvage_mcap(self.f, self.size, decode=False)
            raise self.fail(
                f"file cut short (no summary or footer): {sal.describe()}; expected a "
                "complete MCAP file (--strict refuses to recover it)"
            )
        parts: dict[int, list[dict[str, Any]]] = {}
        layouts: dict[int, Any] = {}
        decoders: dict[int, Any] = {}
        info: dict[str, Any] = {}
        slow: set[int] = set()

        def on_stream(raw, offsets, sal: Salvage) -> None:
            for cid, offs in offsets.items():
                ch = sal.channels.get(cid)
                kind = sal.schemas.get(ch[1], ("",))[0] if ch else ""
                if kind not in (JOINT_STATE, WRENCH_STAMPED):
                    continue
                where = np.asarray(offs, np.int64)
                if fast and cid not in slow:
                    try:
                        if cid not in layouts:
                            layouts[cid] = self._learn(raw, int(where[0]), kind)
                        parts.setdefault(cid, []).append(
                            self._extract(raw, where, cid, layouts[cid]))
                        continue
                    except (_Mismatch, struct.error, ValueError, UnicodeDecodeError):
                        slow.add(cid)  # this and later streams message by message
                parts.setdefault(cid, []).append(
                    self._decode_stream(raw, offs, cid, kind, ch[0], sal, decoders, info))

        sal = salvage_mcap(self.f, self.size, on_stream)
        where = sal.describe()
        md = sal.metadata
        lost_meta = [n for n in ("surfid", "session", "source", "robot", "meta", "notes")
                     if n not in md]
        if lost_meta:
            raise self.fail(
                f"file cut short (no summary or footer): {where}; its metadata records "
                f"({', '.join(lost_meta)}) are lost (written at the end of the file by "
                "older surfid versions, or the cut is before them): nothing to recover"
            )
        version = int(md["surfid"]["format_version"])
        if version > FORMAT_VERSION:
            raise self.fail(
                f"session format {version} is newer than this surfid reads "
                f"({FORMAT_VERSION}); update surfid"
            )
        by_topic = {ch[0]: (cid, sal.schemas.get(ch[1], ("",))[0])
                    for cid, ch in sal.channels.items()}
        fields, want = self._wanted(md, {t: k for t, (_, k) in by_topic.items()})
        gathered: dict[str, dict[str, Any]] = {}
        for topic in want:
            cid = by_topic[topic][0]
            ps = parts.get(cid, [])
            arrays = {k: np.concatenate([p[k] for p in ps]) for k in ps[0] if k != "_layout"} \
                if ps else {"sec": np.zeros(0, np.int64), "nsec": np.zeros(0, np.int64)}
            arrays["_layout"] = (layouts[cid][3] if cid in layouts else
                                 info.get(topic, () if want[topic] == JOINT_STATE else ""))
            gathered[topic] = arrays
        main = [TOPIC_JOINTS, TOPIC_WRENCH] + (
            [TOPIC_REFERENCE] if TOPIC_REFERENCE in want else [])
        n = min(gathered[t]["sec"].shape[0] for t in main)
        total = int(md["session"]["n_samples"])
        if n == 0:
            raise self.fail(
                f"file cut short (no summary or footer): {where}; no complete sample "
                f"(of {total}) before that: nothing to recover"
            )
        for topic in main:
            gathered[topic] = {k: (v[:n] if isinstance(v, np.ndarray) else v)
                               for k, v in gathered[topic].items()}
        js = gathered[TOPIC_JOINTS]
        last = int(js["sec"][-1]) * 10**9 + int(js["nsec"][-1])
        for topic in want:
            if topic in main:
                continue
            a = gathered[topic]
            keep = a["sec"] * 10**9 + a["nsec"] <= last
            gathered[topic] = {k: (v[keep] if isinstance(v, np.ndarray) else v)
                               for k, v in a.items()}
        sess = dict(md["session"])
        sess["n_samples"] = str(n)
        ranges = [[a, min(b, n)] for a, b in json.loads(sess.get("invalid_ranges", "[]"))
                  if a < n]
        sess["invalid_ranges"] = json.dumps(ranges)
        md = {**md, "session": sess}
        counts = {topic: int(a["sec"].shape[0]) for topic, a in gathered.items()}
        log, meta = self._assemble(md, gathered, fields, library, counts,
                                   fast_path=fast and not slow)
        lost = total - n
        note = (
            f"{self.path}: file cut short (no summary or footer; the writer stopped "
            f"mid-write?): {where}; recovered {n} of {total} samples, t = "
            f"{log.t[0]:.3f}..{log.t[-1]:.3f} s ({lost} samples lost)"
        )
        log = log.with_notes(Note(kind="warning", step="ingest", message=note, count=lost))
        return log, dataclasses.replace(meta, recovery=note)

    def _decode_stream(self, raw, offs, cid, kind, topic, sal, decoders, info):
        """One stream's messages of channel ``cid``, decoded one by one (``mcap_ros2``)."""
        from mcap.records import Schema
        from mcap_ros2.decoder import DecoderFactory

        if cid not in decoders:
            sid = sal.channels[cid][1]
            name, enc, data = sal.schemas[sid]
            decoders[cid] = DecoderFactory().decoder_for(
                "cdr", Schema(id=sid, name=name, encoding=enc, data=data))
        rows: dict[str, list] = {}
        for off in offs:
            (length,) = struct.unpack_from("<Q", raw, off + 1)
            msg = decoders[cid](bytes(raw[off + _REC_HEAD : off + 9 + length]))
            self._append_decoded(rows, msg, kind, topic, info)
        return self._decoded_arrays(rows, kind, topic, info)

    # -- assembly ------------------------------------------------------------------

    def _assemble(self, md, g, fields, library, counts, *, fast_path: bool):
        sess = md["session"]
        origin = int(sess["time_origin_ns"])
        n = int(sess["n_samples"])
        js = g[TOPIC_JOINTS]
        names = tuple(js["_layout"]) or tuple(json.loads(md["robot"]["joint_names"]))

        def times(arrays) -> NDArray[np.float64]:
            return (arrays["sec"] * 10**9 + arrays["nsec"] - origin) / 1e9

        t = times(js)
        if t.shape[0] != n:
            raise self.fail(f"{TOPIC_JOINTS}: {t.shape[0]} messages, metadata says {n}")
        if len(names) != 6:
            raise self.fail(f"{TOPIC_JOINTS}: expected 6 joints, got {len(names)}")

        def same_stamps(topic: str, key: str) -> NDArray[np.float64]:
            a = g[topic]
            if a["sec"].shape[0] != n or not (
                np.array_equal(a["sec"], js["sec"])
                and np.array_equal(a["nsec"], js["nsec"])
            ):
                raise self.fail(f"{topic}: stamps differ from {TOPIC_JOINTS}")
            if key not in a:
                raise self.fail(f"{topic}: no {key} values")
            return a[key]

        wrench = same_stamps(TOPIC_WRENCH, "wrench") if n else np.zeros((0, 6))
        q = js.get("position", np.zeros((0, 6)))
        q_ref = None
        if "q_ref" in fields:
            q_ref = same_stamps(TOPIC_REFERENCE, "position") if n else np.zeros((0, 6))
        qd = js.get("velocity") if "qd" in fields else None
        tau = js.get("effort") if "tau" in fields else None
        if n == 0:
            qd = np.zeros((0, 6)) if "qd" in fields else None
            tau = np.zeros((0, 6)) if "tau" in fields else None
        elif ("qd" in fields and qd is None) or ("tau" in fields and tau is None):
            raise self.fail(f"{TOPIC_JOINTS}: velocity or effort missing")
        valid = np.ones(n, bool)
        for a, b in json.loads(sess.get("invalid_ranges", "[]")):
            valid[int(a) : int(b)] = False
        src = md["source"]
        extra = {}
        for topic, arrays in g.items():
            if topic in (TOPIC_JOINTS, TOPIC_WRENCH, TOPIC_REFERENCE):
                continue
            extra[topic] = WrenchSeries(
                t=times(arrays),
                wrench=arrays.get("wrench", np.zeros((0, 6))),
                frame_id=arrays["_layout"] or "sensor",
            )
        try:
            log = ProbeLog(
                t=t,
                q=q,
                wrench=wrench,
                valid=valid,
                q_ref=q_ref,
                qd=qd,
                tau=tau,
                source=src.get("path", ""),
                source_sha256=src.get("sha256", ""),
                format=src.get("format", ""),
                robot=sess.get("robot", ""),
                meta=md["meta"],
                notes=tuple(Note.from_dict(d) for d in json.loads(md["notes"]["json"])),
                run=int(src.get("run", 0)),
            )
        except ValueError as err:
            raise self.fail(f"inconsistent session data: {err}") from err
        rob = md["robot"]
        meta = SessionMeta(
            path=str(self.path),
            format_version=int(md["surfid"]["format_version"]),
            surfid_version=md["surfid"].get("surfid_version", ""),
            library=library,
            robot_name=rob.get("name", ""),
            robot_source=rob.get("source", ""),
            robot_toml=rob.get("toml", ""),
            joint_names=names,
            time_origin_ns=origin,
            reader_options=MappingProxyType(
                json.loads(src.get("reader_options") or "{}")
            ),
            topics=MappingProxyType(counts),
            extra_topics=MappingProxyType(extra),
            fast_path=fast_path,
        )
        return log, meta


__all__ = [
    "EXTENSIONS",
    "FORMAT_VERSION",
    "NAME",
    "SCHEMAS",
    "SessionMeta",
    "WrenchSeries",
    "read",
    "read_session",
    "read_session_meta",
    "sniff",
    "write_session",
]


# The names defined here before the split (surfid.io.session_file.X keeps working).
from surfid.io.session_meta import read_session_meta  # noqa: E402
from surfid.io.session_schema import (  # noqa: E402, F401
    _DEFS,
    CHUNK_BYTES,
    FK_BATCH,
    FRAMES,
    LIBRARY,
    RESERVED_TOPICS,
    TOPIC_TF,
    TOPIC_TF_STATIC,
    ZSTD_LEVEL,
    _iso,
    _msgdef,
    _parse_iso_ns,
    _quaternion_from_matrix,
    _ranges,
    _time_origin,
)
from surfid.io.session_write import (  # noqa: E402, F401
    _check_extras,
    _FlangePoses,
    _metadata,
    _topics,
)
