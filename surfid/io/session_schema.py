"""Names, message definitions and containers of the session file format.

Constants (topics, frames, chunk size, compression level), the ROS 2
message definitions written as ``ros2msg`` schemas, :class:`WrenchSeries`,
:class:`SessionMeta` and the time origin rule. The writer is
:mod:`surfid.io.session_write` (and :mod:`surfid.io.session_stream`), the
reader :mod:`surfid.io.session_file`; see ``docs/session-file.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from surfid import __version__
from surfid.io.mcap_records import (
    JOINT_STATE,
    TF_MESSAGE,
    WRENCH_STAMPED,
    quaternion_from_matrix,
)

if TYPE_CHECKING:
    pass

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


