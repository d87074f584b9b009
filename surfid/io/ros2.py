"""Reader for ROS 2 bags stored as MCAP (a lone ``.mcap`` or a bag directory).

Joint angles come from a ``sensor_msgs/msg/JointState`` topic (names matched
to ``robot.joint_names``), the wrench from a
``geometry_msgs/msg/WrenchStamped`` topic (SI, right-handed; its
``frame_id`` says where it is expressed and it is transformed into the sensor
frame S with the robot model). The wrench is aligned onto the joint stamps:
zero-phase low-pass (anti-alias) if it is faster, then linear interpolation.
Messages are decoded one by one with ``mcap_ros2``, since foreign bags vary in
layout. A bag cut short (no summary or footer: the recorder was killed) is read
up to its last complete message, with a warning naming the byte offset where it
stops being readable (``ReadOptions.strict`` refuses it instead). Topics,
frames and time handling: ``docs/formats/ros2.md``.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import struct
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

from surfid.errors import LogFormatError
from surfid.io.base import ReadOptions
from surfid.io.records import Note, ProbeLog
from surfid.io.ros2_frames import _align, _interp, _monotonic, _seconds, _to_sensor
from surfid.io.text import shorten
from surfid.robot.model import RobotModel

NAME = "mcap"
EXTENSIONS = (".mcap",)
MAGIC = b"\x89MCAP0\r\n"

JOINT_STATE_TYPES = ("sensor_msgs/msg/JointState", "sensor_msgs/JointState")
WRENCH_TYPES = ("geometry_msgs/msg/WrenchStamped", "geometry_msgs/WrenchStamped")

JOINT_TOPICS = ("/joint_states",)
"""Preferred JointState topics, in order (else the only JointState topic)."""
REFERENCE_TOPIC = "/joint_reference"
WRENCH_TOPICS = ("/wrench_raw", "/wrench", "/ft_sensor/wrench")
"""Preferred WrenchStamped topics, in order (else the only WrenchStamped topic)."""


def sniff(head: bytes, path: Path) -> bool:
    """True for an MCAP file or a ROS 2 bag directory (with ``metadata.yaml``)."""
    if head.startswith(MAGIC):
        return True
    p = Path(path)
    return p.is_dir() and (p / "metadata.yaml").is_file()


@dataclass
class _Series:
    """The decoded messages of one topic."""

    topic: str
    stamp_ns: list[int] = field(default_factory=list)
    log_ns: list[int] = field(default_factory=list)
    rows: list[list[float]] = field(default_factory=list)
    vel: list[list[float]] = field(default_factory=list)
    eff: list[list[float]] = field(default_factory=list)
    frames: list[str] = field(default_factory=list)
    perms: dict[tuple[str, ...], list[int]] = field(default_factory=dict)


def read(path: Path, robot: RobotModel, options: ReadOptions) -> list[ProbeLog]:
    """Read a ROS 2 MCAP bag into one :class:`ProbeLog` per run.

    Parameters
    ----------
    path : Path
        An ``.mcap`` file or a bag directory holding ``metadata.yaml``.
    robot : RobotModel
        Joint names and the frames for transforming the wrench into S.
    options : ReadOptions
        Time-stamp defect handling (see :mod:`surfid.io.base`).

    Returns
    -------
    logs : list of ProbeLog
        t = 0 at the first joint stamp (``meta["time_origin_ns"]``).

    Raises
    ------
    LogFormatError
        Not MCAP, no usable JointState/WrenchStamped topic, a robot joint
        missing from the messages, an unknown wrench frame, or damage.
    """
    from surfid.io.runs import Locator, build_logs, value_validity

    path = Path(path)
    files = _bag_files(path)
    notes: list[Note] = []
    joints, ref, wrench, info = _decode(path, files, robot, notes, options)
    t0 = joints.stamp_ns[0]
    tj = _seconds(joints.stamp_ns, t0, path, joints.topic)
    q = np.array(joints.rows, dtype=np.float64)
    qd = np.array(joints.vel, dtype=np.float64) if joints.vel else None
    tau = None
    if joints.eff and info["library"].startswith("surfid-session/"):
        tau = np.array(joints.eff, dtype=np.float64)
    elif joints.eff:
        notes.append(
            Note(
                kind="info",
                message=(
                    f"{path}: {joints.topic} efforts (joint torques by ROS convention) "
                    "not used as tau (motor torques)"
                ),
            )
        )
    tw = _seconds(wrench.stamp_ns, t0, path, wrench.topic)
    w = np.array(wrench.rows, dtype=np.float64).reshape(-1, 6)
    frames = np.array(wrench.frames, dtype=object)
    keep = _monotonic(tw, path, wrench.topic, options, notes)
    tw, w, frames = tw[keep], w[keep], frames[keep]
    w = _to_sensor(w, frames, wrench.topic, tw, tj, q, robot, path, notes)
    # implausible wrenches (NaN/Inf, beyond the sensor range) are not aligned:
    # the anti-alias filter would spread them onto good samples
    w_ok, w_notes = value_validity(
        {"wrench": w}, Locator(str(path), None, f"{wrench.topic} "), robot,
        action="not used for the alignment",
    )
    notes.extend(w_notes)
    w = np.where(w_ok[:, None], w, np.nan)
    w_j, align_notes = _align(tj, tw, w, path, wrench.topic)
    notes.extend(align_notes)
    q_ref = None
    if ref is not None:
        tr = _seconds(ref.stamp_ns, t0, path, ref.topic)
        qr = np.array(ref.rows, dtype=np.float64)
        keep = _monotonic(tr, path, ref.topic, options, notes)
        tr, qr = tr[keep], qr[keep]
        if tr.shape == tj.shape and np.array_equal(tr, tj):
            q_ref = qr
        else:
            q_ref = _interp(tj, tr, qr)
            notes.append(
                Note(
                    kind="info",
                    message=(
                        f"{path}: {ref.topic} linearly interpolated onto the "
                        f"{joints.topic} stamps"
                    ),
                )
            )
    meta = {
        "time_origin_ns": str(t0),
        "started": (
            datetime(1970, 1, 1, tzinfo=UTC) + timedelta(microseconds=t0 // 1000)
        ).isoformat(),
        "joint_topic": joints.topic,
        "wrench_topic": wrench.topic,
        "wrench_frame": ",".join(sorted(set(wrench.frames))),
        "mcap_profile": info["profile"],
        "mcap_library": info["library"],
    }
    if ref is not None:
        meta["reference_topic"] = ref.topic
    provenance = {
        "source": str(path),
        "source_sha256": _sha256(path, files),
        "format": NAME,
        "robot": robot.name,
    }
    return build_logs(
        t=tj,
        q=q,
        wrench=w_j,
        q_ref=q_ref,
        qd=qd,
        tau=tau,
        loc=Locator(str(path)),
        options=options,
        declared_period=None,
        provenance=provenance,
        meta=meta,
        notes=notes,
        robot=robot,
    )


# ---------------------------------------------------------------------------
# Files and decoding


def _bag_files(path: Path) -> list[Path]:
    if not path.is_dir():
        return [path]
    meta = path / "metadata.yaml"
    if meta.exists() and not meta.is_file():  # a named pipe would block the read
        raise LogFormatError(
            "metadata.yaml is not a regular file: expected a ROS 2 bag directory",
            path=path,
        )
    try:
        text = meta.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise LogFormatError(
            "expected a ROS 2 bag directory with metadata.yaml "
            f"({err.strerror or err})",
            path=path,
        ) from err
    m = re.search(
        r"^[ \t]*storage_identifier:[ \t]*['\"]?([\w.-]+)", text, re.MULTILINE
    )
    if m and m.group(1) != "mcap":
        raise LogFormatError(
            f"bag storage is {m.group(1)!r}: expected 'mcap' (convert it with "
            "`ros2 bag convert`)",
            path=meta,
        )
    names: list[str] = []
    block = re.search(
        r"^([ \t]*)relative_file_paths:[ \t]*\r?\n((?:\1[ \t]*-.*\n?)+)",
        text,
        re.MULTILINE,
    )
    if block:
        names = [
            x.strip().strip("'\"") for x in re.findall(r"-\s*(.+)", block.group(2))
        ]
    files = [path / Path(x).name for x in names] or sorted(path.glob("*.mcap"))
    missing = [str(f) for f in files if not f.is_file()]
    if missing or not files:
        raise LogFormatError(
            f"bag files missing: {missing or 'no .mcap file'}", path=path
        )
    return files


def _sha256(path: Path, files: list[Path]) -> str:
    """The bag's SHA-256: the file, or a folder's metadata.yaml then its .mcap files."""
    from surfid._files import files_sha256

    try:
        return files_sha256([path] if not path.is_dir() else [path / "metadata.yaml", *files])
    except OSError as err:
        reason = err.strerror or type(err).__name__
        raise LogFormatError(f"cannot read the file: {reason}", path=path) from err


def _decode(path: Path, files: list[Path], robot: RobotModel, notes: list[Note],
            options: ReadOptions | None = None):
    series: dict[str, _Series] = {}
    info: dict[str, Any] = {"profile": "", "library": ""}
    chosen: tuple[str, str | None, str] | None = None
    strict = bool(getattr(options, "strict", False))
    for file in files:
        try:
            with open(file, "rb") as f:
                chosen = _decode_file(f, file, robot, series, info, chosen,
                                      strict=strict, notes=notes)
        except LogFormatError:
            raise
        except IsADirectoryError as err:
            raise LogFormatError(
                "expected an MCAP file or a bag directory", path=file
            ) from err
        except OSError as err:
            raise LogFormatError(
                f"cannot read the file: {err.strerror or err}", path=file
            ) from err
        except Exception as err:  # damaged files make decoders raise anything
            raise LogFormatError(
                f"damaged or not a ROS 2 MCAP file ({type(err).__name__}: {err})",
                path=file,
            ) from err
    jt, rt, wt = chosen  # type: ignore[misc]  # files is never empty
    joints, wrench = series.get(jt, _Series(jt)), series.get(wt, _Series(wt))
    ref = series.get(rt, _Series(rt)) if rt else None
    for s in (joints, wrench, ref):
        if s is None:
            continue
        if not s.stamp_ns:
            raise LogFormatError(f"topic {s.topic}: no messages", path=path)
        if any(v == 0 for v in s.stamp_ns):
            s.stamp_ns = list(s.log_ns)
            notes.append(
                Note(
                    kind="warning",
                    message=(
                        f"{path}: {s.topic} has messages with zero header stamps: the "
                        "MCAP log "
                        "times (receive times) are used instead"
                    ),
                )
            )
    if len(joints.vel) != len(joints.rows):
        joints.vel = []
    if len(joints.eff) != len(joints.rows):
        joints.eff = []
    return joints, ref, wrench, info


def _decode_file(f, file: Path, robot, series, info, chosen, *, strict: bool = False,
                 notes: list[Note] | None = None):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from surfid.io.mcap_records import is_complete

    head = f.read(8)
    if head != MAGIC:
        raise LogFormatError(
            f"expected an MCAP file (magic {MAGIC!r}), found {head!r}", path=file
        )
    size = os.fstat(f.fileno()).st_size
    if not is_complete(f, size):  # no footer: the recorder stopped mid-write
        return _decode_cut_file(f, file, size, robot, series, info, chosen,
                                strict=strict, notes=notes)
    f.seek(0)
    factory = DecoderFactory()
    reader = make_reader(f, decoder_factories=[factory])
    header = reader.get_header()
    info["profile"], info["library"] = header.profile, header.library
    channels = _channels(reader, f)
    if chosen is None:
        chosen = _choose(channels, file)
    wanted = [t for t in chosen if t]
    _decoders(channels, wanted, factory, file)
    f.seek(0)
    for k, (_, channel, message, msg) in enumerate(
        reader.iter_decoded_messages(topics=wanted, log_time_order=True)
    ):
        _take(series, channel.topic, msg, int(message.log_time), chosen, robot, file, k)
    return chosen


def _decoders(channels, wanted: list[str], factory, file: Path) -> dict[str, Any]:
    """The CDR decoder of every wanted topic; LogFormatError for other encodings."""
    out = {}
    for topic in wanted:
        schema_name, schema_enc, msg_enc, schema = channels[topic]
        if msg_enc != "cdr" or schema_enc != "ros2msg":
            raise LogFormatError(
                f"topic {topic}: message encoding {msg_enc!r}, schema encoding "
                f"{schema_enc!r}: expected 'cdr' with 'ros2msg' schemas",
                path=file,
            )
        # parse the schema once here (the parser prints to stderr on errors)
        with contextlib.redirect_stderr(io.StringIO()):
            try:
                out[topic] = factory.decoder_for(msg_enc, schema)
            except Exception as err:  # the .msg parser raises anything
                raise LogFormatError(
                    f"topic {topic}: cannot parse its {schema_name} schema "
                    f"({type(err).__name__}: {err}); expected a ROS 2 .msg definition",
                    path=file,
                ) from err
    return out


def _take(series, topic: str, msg, log_ns: int, chosen, robot, file: Path, k: int) -> None:
    """Append decoded message ``k`` (of the wanted topics, in log-time order)."""
    jt, _, wt = chosen
    s = series.setdefault(topic, _Series(topic))
    stamp = msg.header.stamp
    s.stamp_ns.append(int(stamp.sec) * 10**9 + int(stamp.nanosec))
    s.log_ns.append(log_ns)
    if topic == wt:
        fo, to = msg.wrench.force, msg.wrench.torque
        s.rows.append([fo.x, fo.y, fo.z, to.x, to.y, to.z])
        s.frames.append(msg.header.frame_id)
    else:
        _joint_row(s, msg, robot, file, topic, k, with_extra=topic == jt)


def _decode_cut_file(f, file: Path, size: int, robot, series, info, chosen, *,
                     strict: bool, notes: list[Note] | None):
    """A bag without footer (cut short): its complete messages, like ``mcap recover``.

    Records are read front to back (:func:`surfid.io.mcap_records.salvage_mcap`): every
    complete chunk, and of the chunk cut short the messages its compression
    frame yields. A warning note names the byte offset where the file stops
    being readable; ``strict`` refuses the file instead.
    """
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    from surfid.io.mcap_records import salvage_mcap

    if strict:
        sal = salvage_mcap(f, size, decode=False)
        raise LogFormatError(
            f"file cut short (no summary or footer): {sal.describe()}; expected a "
            "complete MCAP file (--strict refuses to recover it)",
            path=file,
        )
    kinds = JOINT_STATE_TYPES + WRENCH_TYPES
    kept: list[tuple[int, int, bytes]] = []  # (log time, channel id, CDR data)

    def on_stream(raw, offsets, sal) -> None:
        for cid, offs in offsets.items():
            ch = sal.channels.get(cid)
            if ch is None or sal.schemas.get(ch[1], ("",))[0] not in kinds:
                continue
            for off in offs:
                length, = struct.unpack_from("<Q", raw, off + 1)
                log_ns, = struct.unpack_from("<Q", raw, off + 15)
                kept.append((log_ns, cid, bytes(raw[off + 31 : off + 9 + length])))

    sal = salvage_mcap(f, size, on_stream)
    if sal.header is not None:
        info["profile"], info["library"] = sal.header
    channels: dict[str, tuple[str, str, str, Any]] = {}
    for _cid, (topic, sid, enc, _) in sal.channels.items():
        name, senc, data = sal.schemas.get(sid, ("", "", b""))
        channels[topic] = (name, senc, enc, Schema(id=sid, name=name, encoding=senc,
                                                   data=data))
    if not kept:
        raise LogFormatError(
            f"damaged or not a ROS 2 MCAP file: no summary or footer, {sal.describe()}; "
            "no complete JointState or WrenchStamped message before that: nothing to "
            "recover",
            path=file,
        )
    if chosen is None:
        chosen = _choose(channels, file)
    wanted = [t for t in chosen if t]
    decoders = _decoders(channels, wanted, DecoderFactory(), file)
    topic_of = {cid: ch[0] for cid, ch in sal.channels.items()}
    kept.sort(key=lambda m: m[0])  # stable: file order among equal log times
    first = last = None
    k = 0
    for log_ns, cid, data in kept:
        topic = topic_of[cid]
        if topic not in decoders:
            continue
        _take(series, topic, decoders[topic](data), log_ns, chosen, robot, file, k)
        first = log_ns if first is None else first
        last = log_ns
        k += 1
    if notes is not None:
        span = "" if first is None else f" over {(last - first) / 1e9:.3f} s of log time"
        notes.append(Note(
            kind="warning",
            message=(f"{file}: file cut short (no summary or footer; the recorder stopped "
                     f"mid-write?): {sal.describe()}; recovered {k} complete messages of "
                     f"{', '.join(wanted)}{span}; what followed is lost (its amount is "
                     "unknown without the summary)"),
            count=k,
        ))
    return chosen


def _channels(reader, f) -> dict[str, tuple[str, str, str, Any]]:
    """topic -> (schema name, schema encoding, message encoding, schema record)."""
    out: dict[str, tuple[str, str, str, Any]] = {}
    summary = reader.get_summary()
    if summary is not None and summary.channels:
        for ch in summary.channels.values():
            sc = summary.schemas.get(ch.schema_id)
            out[ch.topic] = (
                sc.name if sc else "",
                sc.encoding if sc else "",
                ch.message_encoding,
                sc,
            )
        return out
    f.seek(0)
    for schema, ch, _ in reader.iter_messages(log_time_order=False):
        if ch.topic not in out:
            out[ch.topic] = (
                schema.name if schema else "",
                schema.encoding if schema else "",
                ch.message_encoding,
                schema,
            )
    return out


def _choose(channels, file: Path) -> tuple[str, str | None, str]:
    listing = ", ".join(
        f"{t} ({v[0] or 'no schema'})" for t, v in sorted(channels.items())
    )
    js = [t for t, v in channels.items() if v[0] in JOINT_STATE_TYPES]
    ws = [t for t, v in channels.items() if v[0] in WRENCH_TYPES]

    def pick(cands: list[str], preferred: tuple[str, ...], kind: str) -> str:
        if not cands:
            raise LogFormatError(
                f"no {kind} topic: expected one; found "
                f"{shorten(listing, 200) or 'no topics'}",
                path=file,
            )
        for p in preferred:
            if p in cands:
                return p
        if len(cands) == 1:
            return cands[0]
        raise LogFormatError(
            f"several {kind} topics ({', '.join(sorted(cands))}): expected one, or one "
            f"named {' or '.join(preferred)}",
            path=file,
        )

    jt = pick(
        [t for t in js if t != REFERENCE_TOPIC] or js,
        JOINT_TOPICS,
        "sensor_msgs/msg/JointState",
    )
    wt = pick(ws, WRENCH_TOPICS, "geometry_msgs/msg/WrenchStamped")
    rt = REFERENCE_TOPIC if REFERENCE_TOPIC in js and REFERENCE_TOPIC != jt else None
    return jt, rt, wt


def _joint_row(
    s: _Series,
    msg,
    robot: RobotModel,
    file: Path,
    topic: str,
    k: int,
    *,
    with_extra: bool,
) -> None:
    names = tuple(msg.name)
    perm = s.perms.get(names)
    if perm is None:
        missing = [j for j in robot.joint_names if j not in names]
        if missing:
            raise LogFormatError(
                f"topic {topic}, message {k}: joint {missing[0]!r} of robot "
                f"{robot.name!r} missing; the message names "
                f"{shorten(str(list(names)))}, "
                "expected "
                "all "
                f"of {list(robot.joint_names)}",
                path=file,
            )
        perm = [names.index(j) for j in robot.joint_names]
        s.perms[names] = perm
    pos = msg.position
    if len(pos) != len(names):
        raise LogFormatError(
            f"topic {topic}, message {k}: {len(pos)} positions for {len(names)} names",
            path=file,
        )
    s.rows.append([pos[i] for i in perm])
    if not with_extra:
        return
    for attr, out in (("velocity", s.vel), ("effort", s.eff)):
        v = getattr(msg, attr)
        if len(v) == len(names):
            out.append([v[i] for i in perm])


# The names defined here before the split (surfid.io.ros2.X keeps working).
from surfid.io.ros2_frames import (  # noqa: E402, F401
    BASE_FRAMES,
    FLANGE_FRAMES,
    SENSOR_FRAMES,
    TCP_FRAMES,
    _frame2sensor,
)

__all__ = [
    "BASE_FRAMES",
    "EXTENSIONS",
    "FLANGE_FRAMES",
    "NAME",
    "SENSOR_FRAMES",
    "TCP_FRAMES",
    "read",
    "sniff",
]
