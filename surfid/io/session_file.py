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
import math
import os
import struct
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from surfid import __version__
from surfid.errors import LogFormatError
from surfid.io.mcap_records import (
    _REC_HEAD,
    JOINT_STATE,
    MAGIC,
    TF_MESSAGE,
    WRENCH_STAMPED,
    ChunkReader,
    Salvage,
    Topic,
    _joint_state_layout,
    _Mismatch,
    _string,
    _string_map,
    _tf_layout,
    _wrench_layout,
    header_library,
    is_complete,
    pose7,
    quaternion_from_matrix,
    salvage_mcap,
)
from surfid.io.mcap_records import write_mcap as _write_mcap
from surfid.io.records import Note, ProbeLog
from surfid.io.text import snippet
from surfid.robot.kinematics import forward_kinematics, tcp2sensor
from surfid.robot.model import RobotModel

if TYPE_CHECKING:
    from surfid.io.base import ReadOptions

NAME = "session"
EXTENSIONS = (".mcap",)
FORMAT_VERSION = 1
LIBRARY_PREFIX = "surfid-session/"
LIBRARY = f"{LIBRARY_PREFIX}{FORMAT_VERSION} surfid/{__version__}"

TOPIC_JOINTS = "/joint_states"
TOPIC_WRENCH = "/wrench_raw"
TOPIC_REFERENCE = "/joint_reference"
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
RESERVED_TOPICS = (
    TOPIC_JOINTS,
    TOPIC_WRENCH,
    TOPIC_REFERENCE,
    TOPIC_TF,
    TOPIC_TF_STATIC,
)
FRAMES = ("base", "flange", "sensor", "tcp")
_quaternion_from_matrix = quaternion_from_matrix  # the older private name

CHUNK_BYTES = 1 << 20  #: target uncompressed chunk size [bytes]; small enough for cache
ZSTD_LEVEL = -5  #: a fast level: 2x faster than level 1 for a 9% larger file
FK_BATCH = 4096  #: samples per forward-kinematics batch for /tf (fastest measured)

# ---------------------------------------------------------------------------
# ROS 2 message definitions (ros2msg: top-level type, then its dependencies)

_DEFS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Wrench": (
        "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"
    ),
    "geometry_msgs/Transform": (
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
    ),
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform "
        "transform\n"
    ),
}


def _msgdef(top: str, deps: tuple[str, ...]) -> str:
    parts = [top]
    for name in deps:
        parts.append("=" * 80 + f"\nMSG: {name}\n" + _DEFS[name])
    return "\n".join(parts)


SCHEMAS = {
    JOINT_STATE: _msgdef(
        "std_msgs/Header header\n\nstring[] name\nfloat64[] position\n"
        "float64[] velocity\nfloat64[] effort\n",
        ("std_msgs/Header", "builtin_interfaces/Time"),
    ),
    WRENCH_STAMPED: _msgdef(
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
        (
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Wrench",
            "geometry_msgs/Vector3",
        ),
    ),
    TF_MESSAGE: _msgdef(
        "geometry_msgs/TransformStamped[] transforms\n",
        (
            "geometry_msgs/TransformStamped",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ),
    ),
}

# ---------------------------------------------------------------------------
# Public containers


@dataclass(frozen=True, slots=True, kw_only=True)
class WrenchSeries:
    """A wrench time series for an extra ``WrenchStamped`` topic.

    Attributes
    ----------
    t : ndarray, shape (m,)
        Time [s] on the session's time base, strictly increasing.
    wrench : ndarray, shape (m, 6)
        [Fx, Fy, Fz, Mx, My, Mz] [N, N·m] in frame ``frame_id``.
    frame_id : str
        Frame the wrench is expressed in (e.g. ``"sensor"``).
    """

    t: NDArray[np.float64]
    wrench: NDArray[np.float64]
    frame_id: str = "sensor"

    def __post_init__(self) -> None:
        t = np.array(self.t, dtype=np.float64).reshape(-1)
        w = np.array(self.wrench, dtype=np.float64)
        if w.shape != (t.shape[0], 6):
            raise ValueError(f"wrench: expected shape ({t.shape[0]}, 6), got {w.shape}")
        if not np.all(np.isfinite(t)) or (t.size > 1 and np.any(np.diff(t) <= 0)):
            raise ValueError("t: expected finite, strictly increasing time stamps")
        if not isinstance(self.frame_id, str) or not self.frame_id:
            raise ValueError(
                f"frame_id: expected a non-empty string, got {self.frame_id!r}"
            )
        t.setflags(write=False)
        w.setflags(write=False)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "wrench", w)


@dataclass(frozen=True, slots=True, kw_only=True)
class SessionMeta:
    """What a session file records besides the :class:`ProbeLog`.

    Attributes
    ----------
    path : str
        The session file.
    format_version : int
        Session format version (``FORMAT_VERSION`` when written by this surfid).
    surfid_version, library : str
        Writer's surfid version and the MCAP header's library string.
    robot_name, robot_source, robot_toml : str
        Robot description used at ingest (the full TOML text).
    joint_names : tuple of str
        Joint names of ``/joint_states``, in the order of ``ProbeLog.q``.
    time_origin_ns : int
        ROS time [ns since the Unix epoch] of t = 0.
    reader_options : Mapping
        Reader options used at ingest.
    topics : Mapping[str, int]
        Message count per topic.
    extra_topics : Mapping[str, WrenchSeries]
        ``WrenchStamped`` topics other than ``/wrench_raw`` (e.g.
        ``/wrench_contact``), on the session's time base.
    fast_path : bool
        True if every topic was gathered by the vectorised path.
    recovery : str
        "" for a complete file; for a file cut short (no summary or footer),
        the warning saying where it stops being readable and what was lost
        (also in the log's notes).
    """

    path: str
    format_version: int
    surfid_version: str
    library: str
    robot_name: str
    robot_source: str
    robot_toml: str
    joint_names: tuple[str, ...]
    time_origin_ns: int
    reader_options: Mapping[str, Any] = field(default_factory=dict)
    topics: Mapping[str, int] = field(default_factory=dict)
    extra_topics: Mapping[str, WrenchSeries] = field(default_factory=dict)
    fast_path: bool = True
    recovery: str = ""



# ---------------------------------------------------------------------------
# Time origin


def _parse_iso_ns(text: str) -> int | None:
    try:
        dt = datetime.fromisoformat(text.strip())
    except (ValueError, TypeError):
        return None
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=UTC)
    return (dt - datetime(1970, 1, 1, tzinfo=UTC)) // timedelta(microseconds=1) * 1000


def _time_origin(meta: Mapping[str, str], t_min: float) -> tuple[int, str]:
    """ROS time [ns] of t = 0 and the rule that chose it (docs/session-file.md)."""
    raw = meta.get("time_origin_ns")
    if raw is not None:
        try:
            v = int(str(raw).strip())
        except ValueError:
            v = -1
        if v >= 0:
            return v, "meta time_origin_ns"
    started = meta.get("started")
    if started:
        v = _parse_iso_ns(str(started))
        if v is not None and v >= 0:
            return v, "meta started (naive times taken as UTC)"
    if t_min < 0:
        rule = "Unix epoch plus whole seconds making t >= 0"
        return math.ceil(-t_min) * 10**9, rule
    return 0, "Unix epoch"


def _iso(ns: int) -> str:
    dt = datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=ns // 1000)
    return dt.isoformat()


def _ranges(mask: NDArray[np.bool_]) -> list[list[int]]:
    """Half-open index ranges [start, stop) where ``mask`` is True."""
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.flatnonzero(np.diff(m))
    return [[int(a), int(b)] for a, b in zip(d[::2], d[1::2], strict=True)]


# ---------------------------------------------------------------------------
# Writing


def write_session(
    log: ProbeLog,
    path: str | os.PathLike[str],
    robot: RobotModel,
    *,
    extra_topics: Mapping[str, WrenchSeries | tuple] | None = None,
    options: ReadOptions | None = None,
    compression: str = "zstd",
) -> None:
    """Write ``log`` as a session file (ROS 2 MCAP), atomically.

    Parameters
    ----------
    log : ProbeLog
        The run to store.
    path : path-like
        Output file; written to a temporary file beside it, then renamed.
    robot : RobotModel
        Robot description: joint names, the forward kinematics for ``/tf``
        and the TOML text recorded in the ``robot`` metadata.
    extra_topics : Mapping[str, WrenchSeries or (t, wrench, frame_id)], optional
        More ``geometry_msgs/msg/WrenchStamped`` topics, e.g.
        ``{"/wrench_contact": (t (m,), wrench (m, 6), "sensor")}``, with t [s]
        on the session's time base and the wrench [N, N·m].
    options : ReadOptions, optional
        Reader options used to read the source, recorded in ``source``.
    compression : {"zstd", "lz4", ""}
        Chunk compression.

    Raises
    ------
    ValueError
        Bad ``extra_topics``, unknown ``compression``, or time stamps that do
        not fit ROS time (before 1970, after 2038, closer than 1 ns).
    OSError
        The file cannot be written (nothing is left behind).

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from surfid.robot import load_robot
    >>> robot = load_robot("irb2000")
    >>> log = ProbeLog(t=[0.0, 0.005], q=np.zeros((2, 6)), wrench=np.zeros((2, 6)))
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     out = pathlib.Path(tmp) / "run.mcap"
    ...     write_session(log, out, robot)
    ...     back, meta = read_session(out)
    >>> back.n, meta.joint_names[0]
    (2, 'joint_1')
    """
    if compression not in ("zstd", "lz4", ""):
        raise ValueError(
            f"compression: expected 'zstd', 'lz4' or '', got {compression!r}"
        )
    extras = _check_extras(extra_topics)
    path = Path(path)
    t_all = [log.t] + [s.t for s in extras.values()]
    t_min = min((float(x.min()) for x in t_all if x.size), default=0.0)
    origin, rule = _time_origin(log.meta, t_min)

    def to_ns(t: NDArray[np.float64], what: str) -> NDArray[np.int64]:
        ns = origin + np.round(t * 1e9).astype(np.int64)
        if ns.size and (ns.min() < 0 or ns.max() >= 2**31 * 10**9):
            raise ValueError(f"{what}: time stamps outside ROS time (1970..2038)")
        if ns.size > 1 and np.any(np.diff(ns) <= 0):
            raise ValueError(f"{what}: time stamps closer than 1 ns cannot be stored")
        return ns

    stamps = to_ns(log.t, "t")
    extra_ns = {name: to_ns(s.t, name) for name, s in extras.items()}
    union = stamps
    if extra_ns:
        union = np.unique(np.concatenate([stamps, *extra_ns.values()]))
    rows_main = np.searchsorted(union, stamps)
    topics = _topics(log, robot, rows_main, union, extras, extra_ns)
    meta_records = _metadata(log, robot, options, origin, rule, extras)
    from surfid._files import atomic_writer

    with atomic_writer(path, buffering=1 << 20) as f:
        _write_mcap(
            f,
            topics,
            union,
            meta_records,
            compression,
            library=LIBRARY,
            schemas=SCHEMAS,
            chunk_bytes=CHUNK_BYTES,
            zstd_level=ZSTD_LEVEL,
        )


def _check_extras(extra_topics) -> dict[str, WrenchSeries]:
    out: dict[str, WrenchSeries] = {}
    for name, value in (extra_topics or {}).items():
        if (
            not isinstance(name, str)
            or not name.startswith("/")
            or name in RESERVED_TOPICS
        ):
            raise ValueError(
                f"extra_topics: expected a topic name starting with '/' and not one of "
                f"{', '.join(RESERVED_TOPICS)}, got {name!r}"
            )
        if isinstance(value, WrenchSeries):
            out[name] = value
            continue
        try:
            t, wrench, frame_id = value
        except (TypeError, ValueError) as err:
            raise ValueError(
                f"extra_topics[{name!r}]: expected (t, wrench, frame_id), got {value!r}"
            ) from err
        try:
            out[name] = WrenchSeries(t=t, wrench=wrench, frame_id=frame_id)
        except ValueError as err:
            raise ValueError(f"extra_topics[{name!r}]: {err}") from err
    return out


def _topics(log, robot, rows_main, union, extras, extra_ns) -> list[Topic]:
    names = tuple(robot.joint_names)
    n_vel = 6 if log.qd is not None else 0
    n_eff = 6 if log.tau is not None else 0
    values = {"position": log.q}
    if log.qd is not None:
        values["velocity"] = log.qd
    if log.tau is not None:
        values["effort"] = log.tau
    topics = [
        Topic(
            TOPIC_JOINTS,
            JOINT_STATE,
            _joint_state_layout(names, "", 6, n_vel, n_eff),
            rows_main,
            values,
        ),
        Topic(
            TOPIC_WRENCH,
            WRENCH_STAMPED,
            _wrench_layout("sensor"),
            rows_main,
            {"wrench": log.wrench},
        ),
    ]
    if log.q_ref is not None:
        topics.append(
            Topic(
                TOPIC_REFERENCE,
                JOINT_STATE,
                _joint_state_layout(names, "", 6, 0, 0),
                rows_main,
                {"position": log.q_ref},
            )
        )
    # /tf_static: the two constant transforms, once (latched: transient local);
    # /tf: base -> flange for every sample whose joint values are finite, from the
    # forward kinematics, computed chunk by chunk while the writer compresses
    static = [
        ("flange", "sensor", pose7(robot.sensor.sensor2flange()[None])[0]),
        ("sensor", "tcp", pose7(tcp2sensor(robot)[None])[0]),
    ]
    ok = np.all(np.isfinite(log.q), axis=1)
    q_ok = log.q if ok.all() else log.q[ok]
    flange_poses = _FlangePoses(robot, q_ok)
    topics.insert(
        0,
        Topic(
            TOPIC_TF_STATIC,
            TF_MESSAGE,
            _tf_layout(static),
            rows_main[:1] if rows_main.size else rows_main,
            {},
            stamps=("tf0", "tf1"),
            durability=1,
            depth=1,
        ),
    )
    topics.append(
        Topic(
            TOPIC_TF,
            TF_MESSAGE,
            _tf_layout([("base", "flange", np.zeros(7))]),
            rows_main[ok],
            {"tf0_pose": flange_poses},
            stamps=("tf0",),
        )
    )
    for name, series in extras.items():
        topics.append(
            Topic(
                name,
                WRENCH_STAMPED,
                _wrench_layout(series.frame_id),
                np.searchsorted(union, extra_ns[name]),
                {"wrench": series.wrench},
            )
        )
    return topics


class _FlangePoses:
    """``(a, b) -> (b - a, 7)`` flange poses of ``q[a:b]``, computed in batches.

    The writer asks for consecutive ranges of a chunk's size. The forward
    kinematics and the quaternions run on :data:`FK_BATCH` samples at a time
    (a quarter less CPU than a chunk's thousand: fewer numpy calls, still in
    cache), and each batch is kept until the ranges move past it. Each pose
    depends on its own joint values and the fixed batch boundaries only, so
    the file stays the same for the same log.
    """

    def __init__(self, robot: RobotModel, q: NDArray[np.float64]) -> None:
        self.robot = robot
        self.q = q
        self.batch = -1
        self.poses = np.zeros((0, 7))

    def __call__(self, a: int, b: int) -> NDArray[np.float64]:
        parts = []
        while a < b:
            j = a // FK_BATCH
            lo = j * FK_BATCH
            if j != self.batch:
                q = self.q[lo : lo + FK_BATCH]
                self.poses = pose7(forward_kinematics(self.robot, q))
                self.batch = j
            hi = min(b, lo + FK_BATCH)
            parts.append(self.poses[a - lo : hi - lo])
            a = hi
        if len(parts) == 1:
            return parts[0]
        return np.concatenate(parts) if parts else np.zeros((0, 7))


def _metadata(
    log, robot, options, origin, rule, extras
) -> list[tuple[str, dict[str, str]]]:
    if options is None:
        opts: dict[str, Any] = {}
    elif dataclasses.is_dataclass(options):
        opts = dataclasses.asdict(options)
    else:
        opts = dict(options)
    fields = [f for f in ("q_ref", "qd", "tau") if getattr(log, f) is not None]
    return [
        (
            "surfid",
            {"surfid_version": __version__, "format_version": str(FORMAT_VERSION)},
        ),
        (
            "robot",
            {
                "name": robot.name,
                "source": robot.source,
                "joint_names": json.dumps(list(robot.joint_names)),
                "toml": robot.toml_text,
            },
        ),
        (
            "source",
            {
                "path": log.source,
                "sha256": log.source_sha256,
                "format": log.format,
                "run": str(log.run),
                "reader_options": json.dumps(opts, sort_keys=True),
            },
        ),
        ("meta", {str(k): str(v) for k, v in log.meta.items()}),
        ("notes", {"json": json.dumps([n.to_dict() for n in log.notes])}),
        (
            "session",
            {
                "robot": log.robot,
                "n_samples": str(log.n),
                "fields": ",".join(fields),
                "time_origin_ns": str(origin),
                "time_origin": _iso(origin),
                "time_origin_rule": rule,
                "invalid_count": str(int(np.count_nonzero(~log.valid))),
                "invalid_ranges": json.dumps(_ranges(~log.valid)),
                "extra_topics": json.dumps(sorted(extras)),
            },
        ),
    ]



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
