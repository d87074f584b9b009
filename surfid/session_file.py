"""The canonical session file: one probing run as a ROS 2 MCAP file.

:func:`write_session` stores a :class:`~surfid.session.ProbeLog` as an MCAP
file with profile ``ros2`` (``ros2msg`` schemas, ``cdr`` messages only) that
Foxglove, PlotJuggler and the ``rosbags`` library open as it is;
:func:`read_session` reads it back, fast: the message layouts are fixed, so
each topic is gathered from the decompressed chunks with one vectorised numpy
operation per chunk instead of decoding message by message (with a per-message
``mcap_ros2`` fallback when a layout differs). Topics, metadata records, the
time origin and the validity encoding are documented in
``docs/session-file.md``.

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
import secrets
import struct
import threading
import zlib
from collections import deque
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid import __version__
from surfid.errors import LogFormatError
from surfid.robot.kinematics import forward_kinematics, tcp2sensor
from surfid.robot.model import RobotModel
from surfid.session import Note, ProbeLog

if TYPE_CHECKING:
    from surfid.io.base import ReadOptions

NAME = "session"
EXTENSIONS = (".mcap",)
FORMAT_VERSION = 1
LIBRARY_PREFIX = "surfid-session/"
LIBRARY = f"{LIBRARY_PREFIX}{FORMAT_VERSION} surfid/{__version__}"
MAGIC = b"\x89MCAP0\r\n"

TOPIC_JOINTS = "/joint_states"
TOPIC_WRENCH = "/wrench_raw"
TOPIC_REFERENCE = "/joint_reference"
TOPIC_TF = "/tf"
RESERVED_TOPICS = (TOPIC_JOINTS, TOPIC_WRENCH, TOPIC_REFERENCE, TOPIC_TF, "/tf_static")
FRAMES = ("base", "flange", "sensor", "tcp")

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

CHUNK_BYTES = 4 << 20  #: target uncompressed chunk size [bytes]
ZSTD_LEVEL = -3  #: a fast level: 2.4x faster than level 1 for a 7% larger file
WORKERS = max(1, min(4, os.cpu_count() or 1))  #: compression threads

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

# rosbag2's offered_qos_profiles, with the enums as integers (the form every rosbag2
# release reads): history 1 = keep last, reliability 1 = reliable, durability
# 2 = volatile (1 = transient local), liveliness 1 = automatic; 0 s = default.
_QOS = (
    "- history: 1\n  depth: {depth}\n  reliability: 1\n"
    "  durability: {durability}\n  deadline:\n    sec: 0\n    nsec: 0\n"
    "  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
    "  avoid_ros_namespace_conventions: false"
)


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


# ---------------------------------------------------------------------------
# CDR layouts: template bytes plus offsets of the variable fields


class _Layout:
    """Byte layout of one little-endian CDR message of fixed size.

    ``buf`` is a template message (encapsulation header included);
    ``fields`` maps a field name to ``(offset, numpy format)``; ``const`` is the
    byte range (after the first stamp) that must equal the template in every
    message of the topic (frame ids, joint names, sequence lengths).
    """

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")
        self.fields: dict[str, tuple[int, Any]] = {}
        self.const = (12, 12)

    def _align(self, n: int) -> None:
        self.buf += bytes((-(len(self.buf) - 4)) % n)

    def stamp(self, name: str) -> None:
        self._align(4)
        self.fields[name + "_sec"] = (len(self.buf), "<i4")
        self.fields[name + "_nsec"] = (len(self.buf) + 4, "<u4")
        self.buf += bytes(8)

    def string(self, s: str) -> None:
        b = s.encode()
        self._align(4)
        self.buf += struct.pack("<I", len(b) + 1) + b + b"\0"

    def uint32(self, value: int, name: str | None = None) -> None:
        self._align(4)
        if name:
            self.fields[name] = (len(self.buf), "<u4")
        self.buf += struct.pack("<I", value)

    def doubles(self, name: str, values: ArrayLike) -> None:
        v = np.asarray(values, dtype="<f8").reshape(-1)
        if v.size == 0:
            return
        self._align(8)
        self.fields[name] = (len(self.buf), ("<f8", (v.size,)))
        self.buf += v.tobytes()

    def end_const(self) -> None:
        self.const = (12, len(self.buf))

    @property
    def size(self) -> int:
        return len(self.buf)


def _joint_state_layout(
    names: tuple[str, ...], frame_id: str, n_pos: int, n_vel: int, n_eff: int
) -> _Layout:
    lay = _Layout()
    lay.stamp("stamp")
    lay.string(frame_id)
    lay.uint32(len(names))
    for name in names:
        lay.string(name)
    lay.uint32(n_pos, "n_position")
    lay.end_const()
    lay.doubles("position", np.zeros(n_pos))
    lay.uint32(n_vel, "n_velocity")
    lay.doubles("velocity", np.zeros(n_vel))
    lay.uint32(n_eff, "n_effort")
    lay.doubles("effort", np.zeros(n_eff))
    return lay


def _wrench_layout(frame_id: str) -> _Layout:
    lay = _Layout()
    lay.stamp("stamp")
    lay.string(frame_id)
    lay.end_const()
    lay.doubles("wrench", np.zeros(6))
    return lay


def _tf_layout(edges: list[tuple[str, str, NDArray[np.float64]]]) -> _Layout:
    """TFMessage with one TransformStamped per ``(parent, child, pose (7,))``."""
    lay = _Layout()
    lay.uint32(len(edges))
    for j, (parent, child, pose) in enumerate(edges):
        lay.stamp(f"tf{j}")
        lay.string(parent)
        lay.string(child)
        lay.doubles(f"tf{j}_pose", pose)
    return lay


class _Cursor:
    """Minimal little-endian CDR reader, used to learn a message's layout."""

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[1] != 1:
            raise ValueError("not little-endian CDR")
        self.data = data
        self.pos = 4

    def _align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def uint32(self) -> int:
        self._align(4)
        (v,) = struct.unpack_from("<I", self.data, self.pos)
        self.pos += 4
        return v

    def string(self) -> str:
        n = self.uint32()
        if n == 0 or self.pos + n > len(self.data):
            raise ValueError("bad CDR string")
        s = self.data[self.pos : self.pos + n - 1].decode()
        self.pos += n
        return s

    def skip_doubles(self, n: int) -> None:
        if n:
            self._align(8)
            self.pos += 8 * n


def _learn_joint_state(data: bytes) -> tuple[_Layout, tuple[str, ...]]:
    cur = _Cursor(data)
    cur.pos = 12
    frame_id = cur.string()
    names = tuple(cur.string() for _ in range(cur.uint32()))
    counts = []
    for _ in range(3):
        k = cur.uint32()
        cur.skip_doubles(k)
        counts.append(k)
    return _joint_state_layout(names, frame_id, *counts), names


def _learn_wrench(data: bytes) -> tuple[_Layout, str]:
    cur = _Cursor(data)
    cur.pos = 12
    frame_id = cur.string()
    return _wrench_layout(frame_id), frame_id


# ---------------------------------------------------------------------------
# MCAP record serialisation

_REC_HEAD = (
    31  # message record: opcode, length, channel, sequence, log and publish time
)


def _record(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _str(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _map_str(d: Mapping[str, str]) -> bytes:
    body = b"".join(_str(str(k)) + _str(str(v)) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


def _map_u16_u64(d: Mapping[int, int]) -> bytes:
    body = b"".join(struct.pack("<HQ", k, v) for k, v in d.items())
    return struct.pack("<I", len(body)) + body


class _Sink:
    """File writer that tracks the position and the CRC of what it wrote."""

    def __init__(self, f) -> None:
        self.f = f
        self.pos = 0
        self.crc = 0

    def write(self, b: bytes | memoryview) -> None:
        self.f.write(b)
        self.pos += len(b)
        self.crc = zlib.crc32(b, self.crc)


@dataclass
class _Topic:
    name: str
    schema: str
    layout: _Layout
    rows: NDArray[np.int64]  # rows of the union time base holding a message
    values: dict[str, NDArray[np.float64]]  # layout field -> (m, k) values
    stamps: tuple[str, ...] = ("stamp",)
    durability: int = 2  # volatile
    channel_id: int = 0


def _quaternion_from_matrix(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit quaternions [x, y, z, w], shape (n, 4), w >= 0, from rotations (n, 3, 3).

    Shepperd's method: per sample, the formula built on the largest of
    (trace, m00, m11, m22) is used, so it never divides by a small number.
    """
    m00, m11, m22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    diag = np.stack(
        [m00 + m11 + m22, m00 - m11 - m22, m11 - m00 - m22, m22 - m00 - m11]
    )
    k = np.argmax(diag, axis=0)
    s = 2.0 * np.sqrt(np.maximum(1.0 + np.take_along_axis(diag, k[None], 0)[0], 1e-300))
    inv, quarter = 1.0 / s, 0.25 * s
    d21 = (r[:, 2, 1] - r[:, 1, 2]) * inv
    d02 = (r[:, 0, 2] - r[:, 2, 0]) * inv
    d10 = (r[:, 1, 0] - r[:, 0, 1]) * inv
    a01 = (r[:, 0, 1] + r[:, 1, 0]) * inv
    a02 = (r[:, 0, 2] + r[:, 2, 0]) * inv
    a12 = (r[:, 1, 2] + r[:, 2, 1]) * inv
    cases = [k == 0, k == 1, k == 2]  # else k == 3
    q = np.empty((r.shape[0], 4))
    q[:, 0] = np.select(cases, [d21, quarter, a01], a02)
    q[:, 1] = np.select(cases, [d02, a01, quarter], a12)
    q[:, 2] = np.select(cases, [d10, a02, a12], quarter)
    q[:, 3] = np.select(cases, [quarter, d21, d02], d10)
    q /= np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]
    q[q[:, 3] < 0] *= -1.0
    return q


def _pose7(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """[x, y, z, qx, qy, qz, qw] from transforms (n, 4, 4)."""
    return np.concatenate([t[:, :3, 3], _quaternion_from_matrix(t[:, :3, :3])], axis=1)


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
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb", buffering=1 << 20) as f:
            _write_mcap(f, topics, union, meta_records, compression)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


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


def _topics(log, robot, rows_main, union, extras, extra_ns) -> list[_Topic]:
    names = tuple(robot.joint_names)
    n_vel = 6 if log.qd is not None else 0
    n_eff = 6 if log.tau is not None else 0
    values = {"position": log.q}
    if log.qd is not None:
        values["velocity"] = log.qd
    if log.tau is not None:
        values["effort"] = log.tau
    topics = [
        _Topic(
            TOPIC_JOINTS,
            JOINT_STATE,
            _joint_state_layout(names, "", 6, n_vel, n_eff),
            rows_main,
            values,
        ),
        _Topic(
            TOPIC_WRENCH,
            WRENCH_STAMPED,
            _wrench_layout("sensor"),
            rows_main,
            {"wrench": log.wrench},
        ),
    ]
    if log.q_ref is not None:
        topics.append(
            _Topic(
                TOPIC_REFERENCE,
                JOINT_STATE,
                _joint_state_layout(names, "", 6, 0, 0),
                rows_main,
                {"position": log.q_ref},
            )
        )
    # /tf: FK once, for every sample whose joint values are finite
    ok = np.all(np.isfinite(log.q), axis=1)
    flange2base = forward_kinematics(robot, log.q[ok])
    s2f = robot.sensor.sensor2flange()
    tcp2s = tcp2sensor(robot)
    edges = [
        ("base", "flange", np.zeros(7)),
        ("flange", "sensor", _pose7(s2f[None])[0]),
        ("sensor", "tcp", _pose7(tcp2s[None])[0]),
    ]
    topics.append(
        _Topic(
            TOPIC_TF,
            TF_MESSAGE,
            _tf_layout(edges),
            rows_main[ok],
            {"tf0_pose": _pose7(flange2base)},
            stamps=("tf0", "tf1", "tf2"),
        )
    )
    for name, series in extras.items():
        topics.append(
            _Topic(
                name,
                WRENCH_STAMPED,
                _wrench_layout(series.frame_id),
                np.searchsorted(union, extra_ns[name]),
                {"wrench": series.wrench},
            )
        )
    return topics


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


def _frame_dtype(topics: list[_Topic]) -> tuple[np.dtype, NDArray[np.uint8], list[int]]:
    """Structured dtype of one row of the union time base (every topic's record)."""
    names: list[str] = []
    formats: list[Any] = []
    offsets: list[int] = []
    parts: list[bytes] = []
    starts: list[int] = []
    pos = 0
    for k, tp in enumerate(topics):
        size = _REC_HEAD + tp.layout.size
        starts.append(pos)
        parts.append(
            struct.pack("<BQHIQQ", 5, size - 9, tp.channel_id, 0, 0, 0)
            + bytes(tp.layout.buf)
        )
        for fname, off, fmt in (
            ("seq", 11, "<u4"),
            ("logt", 15, "<u8"),
            ("pubt", 23, "<u8"),
        ):
            names.append(f"{k}:{fname}")
            formats.append(fmt)
            offsets.append(pos + off)
        for fname, (off, fmt) in tp.layout.fields.items():
            if fname.startswith("n_"):
                continue
            names.append(f"{k}:{fname}")
            formats.append(fmt)
            offsets.append(pos + _REC_HEAD + off)
        pos += size
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": pos}
    )
    return dtype, np.frombuffer(b"".join(parts), np.uint8), starts


def _write_mcap(f, topics: list[_Topic], union, meta_records, compression: str) -> None:
    import lz4.frame
    import zstandard

    schema_ids: dict[str, int] = {}
    for tp in topics:
        schema_ids.setdefault(tp.schema, len(schema_ids) + 1)
    for cid, tp in enumerate(topics, start=1):
        tp.channel_id = cid
    schema_recs = [
        _record(
            3,
            struct.pack("<H", sid) + _str(name) + _str("ros2msg") + _str(SCHEMAS[name]),
        )
        for name, sid in schema_ids.items()
    ]
    channel_recs = [
        _record(
            4,
            struct.pack("<HH", tp.channel_id, schema_ids[tp.schema])
            + _str(tp.name)
            + _str("cdr")
            + _map_str(
                {
                    "offered_qos_profiles": _QOS.format(
                        depth=100, durability=tp.durability
                    )
                }
            ),
        )
        for tp in topics
    ]
    out = _Sink(f)
    out.write(MAGIC)
    out.write(_record(1, _str("ros2") + _str(LIBRARY)))
    for rec in schema_recs + channel_recs:
        out.write(rec)

    dtype, template, starts = _frame_dtype(topics)
    sizes = np.array([_REC_HEAD + tp.layout.size for tp in topics], dtype=np.int64)
    sec = (union // 10**9).astype("<i4")
    nsec = (union % 10**9).astype("<u4")
    n_rows = union.shape[0]
    step = max(16, CHUNK_BYTES // dtype.itemsize)
    counts = [0] * len(topics)

    def build(a: int, b: int):
        """Records of union rows [a, b) and their message index entries."""
        m = b - a
        frame = np.empty((m, dtype.itemsize), np.uint8)
        frame[:] = template
        view = frame.view(dtype).reshape(m)
        present = np.zeros((m, len(topics)), bool)
        for k, tp in enumerate(topics):
            ka, kb = np.searchsorted(tp.rows, [a, b])
            if kb == ka:
                continue
            sel: slice | NDArray[np.int64] = (
                slice(None) if kb - ka == m else tp.rows[ka:kb] - a
            )
            present[sel, k] = True
            view[f"{k}:seq"][sel] = np.arange(ka, kb, dtype=np.uint32)
            logt = union[a:b][sel]
            view[f"{k}:logt"][sel] = logt
            view[f"{k}:pubt"][sel] = logt
            for st in tp.stamps:
                view[f"{k}:{st}_sec"][sel] = sec[a:b][sel]
                view[f"{k}:{st}_nsec"][sel] = nsec[a:b][sel]
            for fname, vals in tp.values.items():
                view[f"{k}:{fname}"][sel] = vals[ka:kb]
            counts[k] += int(kb - ka)
        if present.all():
            data = frame.reshape(-1)
            row_start = np.arange(m, dtype=np.int64) * dtype.itemsize
            within = np.broadcast_to(np.asarray(starts, np.int64), (m, len(topics)))
        else:
            data = frame[np.repeat(present, sizes, axis=1)]
            lens = present * sizes
            row_start = np.concatenate([[0], np.cumsum(lens.sum(axis=1))[:-1]])
            within = np.cumsum(lens, axis=1) - lens
        index = []
        for k, tp in enumerate(topics):
            rows = np.flatnonzero(present[:, k])
            if rows.size:
                entries = np.empty((rows.size, 2), "<u8")
                entries[:, 0] = union[a + rows]
                entries[:, 1] = row_start[rows] + within[rows, k]
                index.append((tp.channel_id, entries.tobytes()))
        return data, int(union[a]), int(union[b - 1]), index

    def pack(data: NDArray[np.uint8]) -> tuple[bytes | NDArray[np.uint8], int]:
        """Compressed records and the CRC of the uncompressed ones (worker thread)."""
        crc = zlib.crc32(data)
        if compression == "zstd":
            return zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(data), crc
        if compression == "lz4":
            return lz4.frame.compress(data), crc
        return data, crc

    chunk_indexes: list[bytes] = []

    def emit(data, t0: int, t1: int, index, packed, crc: int) -> None:
        chunk_start = out.pos
        body = (
            struct.pack("<QQQI", t0, t1, data.nbytes, crc)
            + _str(compression)
            + struct.pack("<Q", len(packed))
        )
        out.write(struct.pack("<BQ", 6, len(body) + len(packed)) + body)
        out.write(packed)
        chunk_len = out.pos - chunk_start
        index_offsets: dict[int, int] = {}
        for cid, eb in index:
            index_offsets[cid] = out.pos
            out.write(_record(7, struct.pack("<HI", cid, len(eb)) + eb))
        chunk_indexes.append(
            _record(
                8,
                struct.pack("<QQQQ", t0, t1, chunk_start, chunk_len)
                + _map_u16_u64(index_offsets)
                + struct.pack("<Q", out.pos - chunk_start - chunk_len)
                + _str(compression)
                + struct.pack("<QQ", len(packed), data.nbytes),
            )
        )

    # build on this thread, compress on the workers, write in order on one more
    # thread (numpy copies, zstd, crc32 and file writes release the GIL)
    def emit_when_packed(built, fut) -> None:
        emit(*built, *fut.result())

    with (
        ThreadPoolExecutor(max_workers=WORKERS) as pool,
        ThreadPoolExecutor(max_workers=1) as writer,
    ):
        pending: deque = deque()
        for a in range(0, n_rows, step):
            built = build(a, min(a + step, n_rows))
            fut = pool.submit(pack, built[0])
            pending.append(writer.submit(emit_when_packed, built, fut))
            while len(pending) > 2 * WORKERS + 1:
                pending.popleft().result()
        while pending:
            pending.popleft().result()

    meta_indexes = []
    for name, values in meta_records:
        rec = _record(12, _str(name) + _map_str(values))
        meta_indexes.append(
            _record(13, struct.pack("<QQ", out.pos, len(rec)) + _str(name))
        )
        out.write(rec)
    out.write(_record(15, struct.pack("<I", out.crc)))

    total = sum(counts)
    stats = _record(
        11,
        struct.pack(
            "<QHIIIIQQ",
            total,
            len(schema_ids),
            len(topics),
            0,
            len(meta_records),
            len(chunk_indexes),
            int(union[0]) if total else 0,
            int(union[-1]) if total else 0,
        )
        + _map_u16_u64(
            {tp.channel_id: c for tp, c in zip(topics, counts, strict=True)}
        ),
    )
    summary_start = out.pos
    out.crc = 0
    groups = [
        (3, schema_recs),
        (4, channel_recs),
        (11, [stats]),
        (13, meta_indexes),
        (8, chunk_indexes),
    ]
    offsets = []
    for op, recs in groups:
        if not recs:
            continue
        start = out.pos
        for rec in recs:
            out.write(rec)
        offsets.append(_record(14, struct.pack("<BQQ", op, start, out.pos - start)))
    summary_offset_start = out.pos
    for rec in offsets:
        out.write(rec)
    out.write(struct.pack("<BQQQ", 2, 20, summary_start, summary_offset_start))
    f.write(struct.pack("<I", out.crc))
    f.write(MAGIC)


# ---------------------------------------------------------------------------
# Reading


class _Mismatch(Exception):
    """A topic's messages do not share one fixed layout: use the slow path."""


def _header_library(head: bytes) -> tuple[str, str] | None:
    """``(profile, library)`` of an MCAP header, or None if ``head`` is not MCAP."""
    if len(head) < 25 or head[:8] != MAGIC or head[8] != 1:
        return None
    try:
        (n,) = struct.unpack_from("<I", head, 17)
        profile = head[21 : 21 + n].decode()
        (m,) = struct.unpack_from("<I", head, 21 + n)
        library = head[25 + n : 25 + n + m].decode()
    except (struct.error, UnicodeDecodeError):
        return None
    if len(head) < 25 + n + m:
        return None
    return profile, library


def sniff(head: bytes, path: Path) -> bool:
    """True if ``head`` starts an MCAP file written by surfid's session writer."""
    hl = _header_library(head)
    return hl is not None and hl[1].startswith(LIBRARY_PREFIX)


def read(path: Path, robot: RobotModel, options: ReadOptions) -> list[ProbeLog]:
    """Reader interface: the run of a session file (see :mod:`surfid.io.base`).

    The provenance (``source``, ``source_sha256``, ``format``, ``notes``)
    stays that of the original lab log; a Note names the session file.
    Joint columns are matched to ``robot.joint_names`` by name.
    """
    log, meta = read_session(path)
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
    return [log.with_notes(*notes)]


def read_session(path: str | os.PathLike[str]) -> tuple[ProbeLog, SessionMeta]:
    """Read a session file written by :func:`write_session`.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    log : ProbeLog
        Equal to the log that was written (times within 1 ns); its provenance
        is that of the original lab log.
    meta : SessionMeta

    Raises
    ------
    LogFormatError
        The file is missing, not MCAP, not written by surfid, or damaged.
    """
    return _read_session(Path(path), fast=True)


def _read_session(path: Path, *, fast: bool) -> tuple[ProbeLog, SessionMeta]:
    try:
        with open(path, "rb") as f, contextlib.redirect_stderr(io.StringIO()):
            return _SessionReader(f, path).read(fast=fast)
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


class _SessionReader:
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

    def read(self, *, fast: bool) -> tuple[ProbeLog, SessionMeta]:
        from mcap.reader import SeekingReader

        head = self.f.read(4096)
        hl = _header_library(head)
        if hl is None:
            raise self.fail(
                f"expected an MCAP session file (magic and header), found {head[:8]!r}"
            )
        profile, library = hl
        if not library.startswith(LIBRARY_PREFIX):
            raise self.fail(
                f"expected a surfid session file, found an MCAP file written by "
                f"{library!r} (read it as a ROS 2 bag: --format mcap)"
            )
        if profile != "ros2":
            raise self.fail(f"expected MCAP profile 'ros2', got {profile!r}")
        if self.size < 8 + 37 + 17:
            raise self.fail("file truncated (no footer)")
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
        sess = md["session"]
        by_topic = {}
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            by_topic[ch.topic] = (ch, schema.name if schema else "")
        fields = set(filter(None, sess.get("fields", "").split(",")))
        want = {TOPIC_JOINTS: JOINT_STATE, TOPIC_WRENCH: WRENCH_STAMPED}
        if "q_ref" in fields:
            want[TOPIC_REFERENCE] = JOINT_STATE
        for topic, (_, sname) in by_topic.items():
            if sname == WRENCH_STAMPED:
                want.setdefault(topic, WRENCH_STAMPED)
        for topic, kind in want.items():
            if topic not in by_topic or by_topic[topic][1] != kind:
                raise self.fail(f"topic {topic} ({kind}) missing")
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

    # -- vectorised path ------------------------------------------------------

    def _load_chunk(self, ci) -> tuple[bytes, bytes]:
        """The chunk record plus its message indexes, and the decompressed records.

        Runs on worker threads (``os.pread``; decompression and CRC release the GIL).
        """
        import lz4.frame
        import zstandard

        start = ci.chunk_start_offset
        length = ci.chunk_length + ci.message_index_length
        if start < 8 or length < 49 or start + length > self.size:
            raise self.fail(f"chunk index points outside the file (offset {start})")
        block = self._pread(length, start)
        if len(block) != length or block[0] != 6:
            raise self.fail(f"expected a chunk record at offset {start}")
        usize, crc = struct.unpack_from("<QI", block, 25)
        (nc,) = struct.unpack_from("<I", block, 37)
        comp = block[41 : 41 + nc].decode()
        (clen,) = struct.unpack_from("<Q", block, 41 + nc)
        packed = block[49 + nc : 49 + nc + clen]
        if (
            len(packed) != clen
            or usize > 2**34
            or (comp and usize > 4096 * clen + 2**20)
        ):
            raise self.fail(f"chunk at offset {start}: inconsistent sizes")
        if comp == "zstd":
            raw = zstandard.ZstdDecompressor().decompress(packed, max_output_size=usize)
        elif comp == "lz4":
            raw = lz4.frame.decompress(packed)
        elif comp == "":
            raw = packed
        else:
            raise self.fail(
                f"chunk at offset {start}: unsupported compression {comp!r}"
            )
        if len(raw) != usize or (crc and zlib.crc32(raw) != crc):
            raise self.fail(f"chunk at offset {start}: CRC or size mismatch (damaged)")
        return block, raw

    def _gather_fast(self, summary, chan: dict[int, str], want: dict[str, str]):
        parts: dict[int, list[dict[str, NDArray]]] = {c: [] for c in chan}
        layouts: dict[int, tuple[_Layout, np.dtype, bytes, Any]] = {}
        slow: set[int] = set()
        todo = [
            ci
            for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
            if any(c in chan for c in ci.message_index_offsets)
        ]
        with ThreadPoolExecutor(max_workers=WORKERS) as pool:
            pending: deque = deque()
            for ci in todo:  # load ahead on the workers, extract here in file order
                pending.append((ci, pool.submit(self._load_chunk, ci)))
                if len(pending) > 2 * WORKERS:
                    ci0, fut = pending.popleft()
                    self._chunk(ci0, *fut.result(), chan, want, parts, layouts, slow)
            while pending:
                ci0, fut = pending.popleft()
                self._chunk(ci0, *fut.result(), chan, want, parts, layouts, slow)
        out = {}
        for cid, topic in chan.items():
            if cid in slow:
                continue
            ps = parts[cid]
            if not ps:
                slow.add(cid)  # no message: let the slow path produce empty arrays
                continue
            out[topic] = {k: np.concatenate([p[k] for p in ps]) for k in ps[0]}
            out[topic]["_layout"] = layouts[cid][3]
        return out, slow

    def _chunk(self, ci, block, raw, chan, want, parts, layouts, slow) -> None:
        """Gather every wanted channel of one decompressed chunk (vectorised)."""
        start = ci.chunk_start_offset
        cids = [c for c in ci.message_index_offsets if c in chan and c not in slow]
        for cid in cids:
            rel = ci.message_index_offsets[cid] - start
            if not 0 <= rel < len(block) - 15 or block[rel] != 7:
                raise self.fail(f"chunk at offset {start}: bad message index")
            (nb,) = struct.unpack_from("<I", block, rel + 11)
            if nb % 16 or rel + 15 + nb > len(block):
                raise self.fail(f"chunk at offset {start}: bad message index")
            entries = np.frombuffer(block, "<u8", count=nb // 8, offset=rel + 15)
            offsets = entries[1::2].astype(np.int64)
            if offsets.size == 0:
                continue
            try:
                if cid not in layouts:
                    layouts[cid] = self._learn(raw, int(offsets[0]), want[chan[cid]])
                parts[cid].append(self._extract(raw, offsets, cid, layouts[cid]))
            except (_Mismatch, struct.error, ValueError, UnicodeDecodeError):
                slow.add(cid)
                parts[cid] = []

    @staticmethod
    def _learn(raw: bytes, off: int, kind: str):
        (length,) = struct.unpack_from("<Q", raw, off + 1)
        data = bytes(raw[off + _REC_HEAD : off + 9 + length])
        if kind == JOINT_STATE:
            lay, info = _learn_joint_state(data)
        else:
            lay, info = _learn_wrench(data)
        if (
            lay.size != len(data)
            or bytes(lay.buf[: lay.const[1]])[12:] != data[12 : lay.const[1]]
        ):
            raise _Mismatch
        size = _REC_HEAD + lay.size
        names = ["op", "len", "chan", "enc"]
        formats: list[Any] = ["u1", "<u8", "<u2", ("u1", (4,))]
        offsets = [0, 1, 9, _REC_HEAD]
        c0, c1 = lay.const
        if c1 > c0:
            names.append("const")
            formats.append(("u1", (c1 - c0,)))
            offsets.append(_REC_HEAD + c0)
        for fname, (foff, fmt) in lay.fields.items():
            names.append(fname)
            formats.append(fmt)
            offsets.append(_REC_HEAD + foff)
        dtype = np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": size}
        )
        const = np.frombuffer(bytes(lay.buf[c0:c1]), np.uint8)
        return lay, dtype, const, info

    def _extract(self, raw: bytes, offsets: NDArray[np.int64], cid: int, learned):
        lay, dtype, const, _ = learned
        size = dtype.itemsize
        m = offsets.size
        if offsets[0] < 0 or offsets[-1] + size > len(raw):
            raise _Mismatch
        steps = np.diff(offsets)
        if m == 1 or (steps[0] >= size and np.all(steps == steps[0])):
            stride = int(steps[0]) if m > 1 else size
            rec = np.ndarray(
                (m,), dtype=dtype, buffer=raw, offset=int(offsets[0]), strides=(stride,)
            )
        else:
            if np.any(steps < size):
                raise _Mismatch
            buf = np.frombuffer(raw, np.uint8)
            rows = buf[offsets[:, None] + np.arange(size)]
            rec = rows.view(dtype).reshape(m)
        ok = (
            np.all(rec["op"] == 5)
            and np.all(rec["len"] == size - 9)
            and np.all(rec["chan"] == cid)
            and np.all(rec["enc"][:, :2] == (0, 1))
        )
        if ok and const.size:
            ok = bool(np.all(rec["const"] == const))
        for fname, (foff, _) in lay.fields.items():
            if ok and fname.startswith("n_"):
                (expect,) = struct.unpack_from("<I", lay.buf, foff)
                ok = bool(np.all(rec[fname] == expect))
        if not ok:
            raise _Mismatch
        out = {
            "sec": rec["stamp_sec"].astype(np.int64),
            "nsec": rec["stamp_nsec"].astype(np.int64),
        }
        for fname in ("position", "velocity", "effort", "wrench"):
            if fname in lay.fields:
                out[fname] = np.array(rec[fname], dtype=np.float64)
        return out

    # -- per-message fallback ---------------------------------------------------

    def _gather_slow(self, topics: list[str], want: dict[str, str]):
        from mcap.reader import SeekingReader
        from mcap_ros2.decoder import DecoderFactory

        self.f.seek(0)
        reader = SeekingReader(
            self.f, record_size_limit=self.size, decoder_factories=[DecoderFactory()]
        )
        rows: dict[str, dict[str, list]] = {t: {} for t in topics}
        info: dict[str, Any] = {}
        for _, channel, _, msg in reader.iter_decoded_messages(topics=topics):
            topic = channel.topic
            r = rows[topic]
            r.setdefault("sec", []).append(msg.header.stamp.sec)
            r.setdefault("nsec", []).append(msg.header.stamp.nanosec)
            if want[topic] == JOINT_STATE:
                names = tuple(msg.name)
                if topic not in info:
                    info[topic] = names
                perm = [names.index(j) for j in info[topic]]
                for fname in ("position", "velocity", "effort"):
                    v = list(getattr(msg, fname))
                    r.setdefault(fname, []).append([v[i] for i in perm] if v else [])
            else:
                info.setdefault(topic, msg.header.frame_id)
                w = msg.wrench
                r.setdefault("wrench", []).append(
                    [
                        w.force.x,
                        w.force.y,
                        w.force.z,
                        w.torque.x,
                        w.torque.y,
                        w.torque.z,
                    ]
                )
        out = {}
        for topic in topics:
            r = rows[topic]
            arrays: dict[str, Any] = {
                "sec": np.array(r.get("sec", []), dtype=np.int64),
                "nsec": np.array(r.get("nsec", []), dtype=np.int64),
            }
            for fname, vals in r.items():
                if fname in ("sec", "nsec"):
                    continue
                if not vals or all(len(v) == 0 for v in vals):
                    continue
                if any(len(v) != len(vals[0]) for v in vals):
                    raise self.fail(f"{topic}: {fname} lengths differ between messages")
                arrays[fname] = np.array(vals, dtype=np.float64)
            arrays["_layout"] = info.get(
                topic, () if want[topic] == JOINT_STATE else ""
            )
            out[topic] = arrays
        return out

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
    "sniff",
    "write_session",
]
