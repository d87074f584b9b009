"""Writing a session file: :func:`write_session` (see ``docs/session-file.md``).

The topics (joint states, raw wrench, reference, ``/tf`` from the forward
kinematics, ``/tf_static``, extra wrench topics), the metadata records and
the call of the vectorised MCAP chunk writer (:mod:`surfid.io.mcap_write`).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from surfid import __version__
from surfid.io.mcap_records import (
    JOINT_STATE,
    TF_MESSAGE,
    WRENCH_STAMPED,
    Topic,
    _joint_state_layout,
    _tf_layout,
    _wrench_layout,
    pose7,
)
from surfid.io.mcap_records import write_mcap as _write_mcap
from surfid.io.records import ProbeLog
from surfid.io.session_schema import (
    CHUNK_BYTES,
    FK_BATCH,
    FORMAT_VERSION,
    LIBRARY,
    RESERVED_TOPICS,
    SCHEMAS,
    TOPIC_JOINTS,
    TOPIC_REFERENCE,
    TOPIC_TF,
    TOPIC_TF_STATIC,
    TOPIC_WRENCH,
    ZSTD_LEVEL,
    WrenchSeries,
    _iso,
    _ranges,
    _time_origin,
)
from surfid.robot.kinematics import forward_kinematics, tcp2sensor
from surfid.robot.model import RobotModel

if TYPE_CHECKING:
    from surfid.io.base import ReadOptions
    from surfid.io.session_stream import SessionStream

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
    stream: SessionStream | None = None,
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
    stream : SessionStream, optional
        The chunks made while ``log`` was read (``surfid ingest``,
        :mod:`surfid.io.session_stream`), with its extra topic; used when
        ``log`` is exactly what was streamed, else the file is written from
        ``log`` as without it. The bytes are the same either way.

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
    >>> from surfid.io.session_file import read_session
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
    if stream is not None:
        if extra_topics is not None:
            raise ValueError("extra_topics: give them or a stream, not both")
        if log.n and compression == stream.compression and stream.robot is robot:
            t_min = float(log.t.min())
            origin, rule = _time_origin(log.meta, t_min)
            names = [stream.extra[0]] if stream.extra else []
            meta_records = _metadata(log, robot, options, origin, rule, names)
            if stream.write(log, path, meta_records):
                return
        extra_topics = stream.extra_topics(log)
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
    ok = np.all(np.isfinite(log.q), axis=1)
    q_ok = log.q if ok.all() else log.q[ok]
    return topic_set(
        robot,
        rows_main=rows_main,
        q=log.q,
        wrench=log.wrench,
        q_ref=log.q_ref,
        qd=log.qd,
        tau=log.tau,
        tf_rows=rows_main[ok],
        tf_poses=_FlangePoses(robot, q_ok),
        extras=[
            (name, series.frame_id, np.searchsorted(union, extra_ns[name]), series.wrench)
            for name, series in extras.items()
        ],
    )


def topic_set(robot, *, rows_main, q, wrench, q_ref, qd, tau, tf_rows, tf_poses,
              extras) -> list[Topic]:
    """The session's topics, in channel order, from their rows and values.

    ``q``, ``wrench``, ``q_ref``, ``qd``, ``tau``: per-sample values (arrays,
    or objects sliced like them); ``tf_poses``: ``(a, b) -> poses`` of the
    ``/tf`` messages; ``extras``: ``(topic, frame_id, rows, wrench values)``.
    One definition for :func:`write_session` and the streaming writer, so
    both write the same templates and channels.
    """
    names = tuple(robot.joint_names)
    n_vel = 6 if qd is not None else 0
    n_eff = 6 if tau is not None else 0
    values = {"position": q}
    if qd is not None:
        values["velocity"] = qd
    if tau is not None:
        values["effort"] = tau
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
            {"wrench": wrench},
        ),
    ]
    if q_ref is not None:
        topics.append(
            Topic(
                TOPIC_REFERENCE,
                JOINT_STATE,
                _joint_state_layout(names, "", 6, 0, 0),
                rows_main,
                {"position": q_ref},
            )
        )
    # /tf_static: the two constant transforms, once (latched: transient local);
    # /tf: base -> flange for every sample whose joint values are finite, from the
    # forward kinematics, computed chunk by chunk while the writer compresses
    static = [
        ("flange", "sensor", pose7(robot.sensor.sensor2flange()[None])[0]),
        ("sensor", "tcp", pose7(tcp2sensor(robot)[None])[0]),
    ]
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
            tf_rows,
            {"tf0_pose": tf_poses},
            stamps=("tf0",),
        )
    )
    for name, frame_id, rows, w in extras:
        topics.append(
            Topic(name, WRENCH_STAMPED, _wrench_layout(frame_id), rows, {"wrench": w})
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



