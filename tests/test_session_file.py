"""Session files: round trip, independent readers (rosbags, mcap_ros2), robustness."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from surfid.errors import LogFormatError
from surfid.io.base import ReadOptions
from surfid.io.records import Note, ProbeLog
from surfid.io.session_file import (
    LIBRARY_PREFIX,
    SessionMeta,
    WrenchSeries,
    _quaternion_from_matrix,
    _read_session,
    read,
    read_session,
    sniff,
    write_session,
)
from surfid.robot import forward_kinematics

# strategies
garbage = st.binary(max_size=2048)
mcap_like = st.binary(max_size=2048).map(lambda b: b"\x89MCAP0\r\n" + b)
damage = st.lists(
    st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)),
    min_size=1,
    max_size=6,
)
unit_quaternions = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 1e-3
)

JOINT_TOPICS = ("/joint_states", "/wrench_raw", "/joint_reference")


def make_log(rng, n=240, *, optional=True, nan=True, t0=0.0, meta=None) -> ProbeLog:
    t = t0 + np.arange(n) * 0.005
    t[n // 2 :] += 0.02  # a gap
    q = np.radians([0, 0, 0, 90, 90, 0]) + np.cumsum(rng.normal(size=(n, 6)), 0) * 1e-3
    wrench = rng.normal(size=(n, 6))
    if nan and n > 10:
        q[7, 2] = np.nan
        wrench[9, 4] = np.inf
    kwargs = {}
    if optional:
        kwargs = {
            "q_ref": q + 1e-3,
            "qd": rng.normal(size=(n, 6)),
            "tau": rng.normal(size=(n, 6)),
        }
    return ProbeLog(
        t=t,
        q=q,
        wrench=wrench,
        source="lab/run_017.log",
        source_sha256="ab" * 32,
        format="exc",
        robot="irb2000",
        run=2,
        meta=meta
        if meta is not None
        else {"started": "2000-10-03T10:15:00", "h": "0.005"},
        notes=(
            Note(kind="gap", message="lab/run_017.log:412: gap", line=412, count=4),
            Note(kind="invalid", message="2 NaN rows", count=2, step="ingest"),
        ),
        **kwargs,
    )


def assert_same_log(a: ProbeLog, b: ProbeLog) -> None:
    assert_allclose(a.t, b.t, rtol=0, atol=1e-9)  # ns stamps
    for name in ("q", "wrench", "q_ref", "qd", "tau"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert_array_equal(x, y, err_msg=name)  # bit-exact, NaN/Inf included
    assert_array_equal(a.valid, b.valid)
    for name in ("source", "source_sha256", "format", "robot", "run", "notes"):
        assert getattr(a, name) == getattr(b, name), name
    assert dict(a.meta) == dict(b.meta)


@pytest.fixture(scope="module")
def written(tmp_path_factory, robot):
    rng = np.random.default_rng(7)
    log = make_log(rng)
    tc = log.t[::3] + 0.001
    contact = rng.normal(size=(tc.size, 6))
    path = tmp_path_factory.mktemp("session") / "run.mcap"
    write_session(
        log,
        path,
        robot,
        extra_topics={"/wrench_contact": (tc, contact, "sensor")},
        options=ReadOptions(time_repair="repair"),
    )
    return path, log, (tc, contact)


# ---------------------------------------------------------------------------
# round trip


def test_round_trip_equals_the_written_log(written):
    path, log, (tc, contact) = written
    back, meta = read_session(path)
    assert_same_log(back, log)
    assert isinstance(meta, SessionMeta)
    assert meta.fast_path
    assert meta.joint_names == tuple(f"joint_{i}" for i in range(1, 7))
    assert dict(meta.reader_options) == dataclasses.asdict(
        ReadOptions(time_repair="repair")
    )
    series = meta.extra_topics["/wrench_contact"]
    assert_allclose(series.t, tc, atol=1e-9)
    assert_array_equal(series.wrench, contact)
    assert series.frame_id == "sensor"


def test_fast_path_equals_per_message_fallback(written):
    path, _, _ = written
    fast, mf = _read_session(path, fast=True)
    slow, ms = _read_session(path, fast=False)
    assert mf.fast_path and not ms.fast_path
    assert_same_log(fast, slow)
    assert_array_equal(
        mf.extra_topics["/wrench_contact"].wrench,
        ms.extra_topics["/wrench_contact"].wrench,
    )


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_round_trip_minimal_log_every_compression(tmp_path, robot, rng, compression):
    log = make_log(rng, n=50, optional=False, nan=False, meta={})
    write_session(log, tmp_path / "m.mcap", robot, compression=compression)
    back, _ = read_session(tmp_path / "m.mcap")
    assert_same_log(back, log)
    assert back.q_ref is None and back.qd is None and back.tau is None


def test_round_trip_empty_and_single_sample(tmp_path, robot, rng):
    for n in (0, 1):
        log = make_log(rng, n=n, nan=False)
        write_session(log, tmp_path / f"{n}.mcap", robot)
        back, _ = read_session(tmp_path / f"{n}.mcap")
        assert back.n == n
        assert_same_log(back, log)


def test_explicit_validity_round_trips_even_for_finite_samples(tmp_path, robot, rng):
    log = make_log(rng, n=60, nan=False)
    valid = np.ones(60, bool)
    valid[[0, 5, 6, 7, 59]] = False
    log = dataclasses.replace(log, valid=valid)
    write_session(log, tmp_path / "v.mcap", robot)
    back, _ = read_session(tmp_path / "v.mcap")
    assert_array_equal(back.valid, valid)


def test_large_log_uses_several_chunks_and_stays_exact(
    tmp_path, robot, rng, monkeypatch
):
    import surfid.io.session_write as sw  # the writer's constants live there

    monkeypatch.setattr(sw, "CHUNK_BYTES", 64 * 1024)
    log = make_log(rng, n=3000)
    write_session(
        log,
        tmp_path / "big.mcap",
        robot,
        extra_topics={
            "/wrench_contact": (log.t[1::7], np.ones((len(log.t[1::7]), 6)), "tcp")
        },
    )
    back, meta = read_session(tmp_path / "big.mcap")
    assert meta.fast_path
    assert_same_log(back, log)
    from mcap.reader import make_reader

    with open(tmp_path / "big.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) > 10


def _chunks(path):
    """The chunk records of an MCAP file, in file order."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as f:
        return [
            r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)
        ]


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
def test_every_chunk_is_checksummed_and_damage_is_caught(
    tmp_path, robot, rng, compression
):
    import zlib

    import lz4.frame
    import zstandard

    path = tmp_path / "c.mcap"
    write_session(make_log(rng, n=200), path, robot, compression=compression)
    [chunk] = _chunks(path)
    assert chunk.compression == compression
    if compression == "zstd":
        # the zstd frame carries the checksum of the records; MCAP's CRC is 0
        # ("not computed", which MCAP readers skip)
        assert zstandard.get_frame_parameters(chunk.data).has_checksum
        assert chunk.uncompressed_crc == 0
        records = zstandard.ZstdDecompressor().decompress(chunk.data)
    elif compression == "lz4":
        assert chunk.data[4] & 0x04  # FLG byte: content checksum present
        assert chunk.uncompressed_crc == 0
        records = lz4.frame.decompress(chunk.data)
    else:
        records = chunk.data
        assert chunk.uncompressed_crc == zlib.crc32(records) != 0
    assert len(records) == chunk.uncompressed_size
    data = bytearray(path.read_bytes())
    at = bytes(data).index(chunk.data) + len(chunk.data) // 2
    data[at] ^= 0x10  # one bit in the middle of the chunk's (compressed) records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match="damaged") as err:
        read_session(bad)
    assert str(bad) in str(err.value)


def test_same_log_gives_the_same_bytes(tmp_path, robot, rng, monkeypatch):
    import surfid.io.session_write as sw  # the writer's constants live there

    monkeypatch.setattr(sw, "CHUNK_BYTES", 16 * 1024)  # many chunks in flight
    monkeypatch.setattr(sw, "FK_BATCH", 300)
    log = make_log(rng, n=3000)
    extra = {"/wrench_contact": (log.t[::5] + 1e-4, np.ones((600, 6)), "sensor")}
    for name in ("a", "b"):
        write_session(log, tmp_path / f"{name}.mcap", robot, extra_topics=extra)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    assert len(_chunks(tmp_path / "a.mcap")) > 10


def test_tf_is_the_kinematics_across_batch_and_chunk_boundaries(
    tmp_path, robot, rng, monkeypatch
):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    import surfid.io.session_write as sw  # the writer's constants live there

    monkeypatch.setattr(sw, "CHUNK_BYTES", 8 * 1024)  # about 11 samples a chunk
    monkeypatch.setattr(sw, "FK_BATCH", 37)  # batches straddle the chunks
    log = make_log(rng, n=700)  # sample 7 has a NaN joint: no /tf message
    path = tmp_path / "tf.mcap"
    write_session(log, path, robot)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        tf = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/tf"])]
    ok = np.all(np.isfinite(log.q), axis=1)
    fk = forward_kinematics(robot, log.q[ok])
    assert len(tf) == ok.sum() == log.n - 1
    got = np.array(
        [
            [
                m.transforms[0].transform.translation.x,
                m.transforms[0].transform.translation.y,
                m.transforms[0].transform.translation.z,
            ]
            for m in tf
        ]
    )
    assert_allclose(got, fk[:, :3, 3], atol=1e-12)
    rot = np.array(
        [
            _matrix(r.x, r.y, r.z, r.w)
            for r in (m.transforms[0].transform.rotation for m in tf)
        ]
    )
    assert_allclose(rot, fk[:, :3, :3], atol=1e-12)


# ---------------------------------------------------------------------------
# independent readers


def test_rosbags_reads_the_same_values(written, robot):
    from rosbags.highlevel import AnyReader

    path, log, (_, contact) = written
    origin = 970568100 * 10**9  # 2000-10-03T10:15:00 UTC, the 'started' header
    got: dict[str, list] = {}
    with AnyReader([path]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {
            "/joint_states": "sensor_msgs/msg/JointState",
            "/wrench_raw": "geometry_msgs/msg/WrenchStamped",
            "/joint_reference": "sensor_msgs/msg/JointState",
            "/tf": "tf2_msgs/msg/TFMessage",
            "/tf_static": "tf2_msgs/msg/TFMessage",
            "/wrench_contact": "geometry_msgs/msg/WrenchStamped",
        }
        for conn in reader.connections:  # QoS readable by rosbag2 tools
            [qos] = conn.ext.offered_qos_profiles
            assert qos.reliability.name == "RELIABLE"
            if conn.topic == "/tf_static":  # latched, as tf2's static broadcaster
                assert qos.durability.name == "TRANSIENT_LOCAL" and qos.depth == 1
            else:
                assert qos.durability.name == "VOLATILE" and qos.depth == 100
        for conn, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            got.setdefault(conn.topic, []).append((timestamp, msg))
    js = got["/joint_states"]
    assert len(js) == log.n
    stamps = np.array(
        [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for _, m in js]
    )
    assert_array_equal(stamps, [ts for ts, _ in js])
    assert_allclose((stamps - origin) / 1e9, log.t, atol=1e-9)
    assert all(list(m.name) == list(robot.joint_names) for _, m in js)
    assert_array_equal(np.array([m.position for _, m in js]), log.q)
    assert_array_equal(np.array([m.velocity for _, m in js]), log.qd)
    assert_array_equal(np.array([m.effort for _, m in js]), log.tau)
    ref = got["/joint_reference"]
    assert_array_equal(np.array([m.position for _, m in ref]), log.q_ref)

    def wrenches(items):
        return np.array(
            [
                [
                    m.wrench.force.x,
                    m.wrench.force.y,
                    m.wrench.force.z,
                    m.wrench.torque.x,
                    m.wrench.torque.y,
                    m.wrench.torque.z,
                ]
                for _, m in items
            ]
        )

    assert {m.header.frame_id for _, m in got["/wrench_raw"]} == {"sensor"}
    assert_array_equal(wrenches(got["/wrench_raw"]), log.wrench)
    assert_array_equal(wrenches(got["/wrench_contact"]), contact)
    # /tf: one message per sample with finite joints, base->flange from FK
    tf = got["/tf"]
    ok = np.all(np.isfinite(log.q), axis=1)
    assert len(tf) == ok.sum()
    chains = {
        tuple((t.header.frame_id, t.child_frame_id) for t in m.transforms)
        for _, m in tf
    }
    assert chains == {(("base", "flange"),)}
    fk = forward_kinematics(robot, log.q[ok])
    stamps_ok = stamps[ok]
    for k in range(0, len(tf), 17):
        ts, m = tf[k]
        [tr] = m.transforms
        assert ts == stamps_ok[k]
        assert tr.header.stamp.sec * 10**9 + tr.header.stamp.nanosec == ts
        t = tr.transform
        assert_allclose(
            [t.translation.x, t.translation.y, t.translation.z],
            fk[k, :3, 3],
            atol=1e-12,
        )
        r = t.rotation
        assert_allclose(_matrix(r.x, r.y, r.z, r.w), fk[k, :3, :3], atol=1e-12)
    # /tf_static: the two constant transforms once, at the first stamp
    [(ts, static)] = got["/tf_static"]
    assert ts == stamps[0] and ts <= min(t for t, _ in got["/wrench_contact"])
    assert [(t.header.frame_id, t.child_frame_id) for t in static.transforms] == [
        ("flange", "sensor"),
        ("sensor", "tcp"),
    ]
    s = static.transforms[0].transform.rotation  # S: flange rotated +45 deg about z6
    assert_allclose(
        _matrix(s.x, s.y, s.z, s.w), robot.sensor.sensor2flange()[:3, :3], atol=1e-12
    )
    tcp = static.transforms[1].transform
    assert tcp.translation.z == pytest.approx(robot.tool.free_length)
    assert (tcp.rotation.x, tcp.rotation.y, tcp.rotation.z, tcp.rotation.w) == (
        0.0,
        0.0,
        0.0,
        1.0,
    )


def _matrix(x, y, z, w):
    """Rotation matrix of a unit quaternion (written out, independent of surfid)."""
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_mcap_ros2_decoder_reads_the_same_values(written):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path, log, _ = written
    pos: dict[str, list] = {}
    last = 0
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2" and header.library.startswith(LIBRARY_PREFIX)
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert all(
            "offered_qos_profiles" in c.metadata for c in summary.channels.values()
        )
        for _, channel, message, msg in reader.iter_decoded_messages(
            log_time_order=False
        ):
            assert message.log_time >= last  # written in log-time order
            last = message.log_time
            if channel.topic in ("/joint_states", "/joint_reference"):
                pos.setdefault(channel.topic, []).append(msg.position)
        stats = summary.statistics
        assert stats.message_count == sum(stats.channel_message_counts.values())
        md = {m.name: m.metadata for m in reader.iter_metadata()}
    assert_array_equal(np.array(pos["/joint_states"]), log.q)
    assert_array_equal(np.array(pos["/joint_reference"]), log.q_ref)
    assert set(md) == {"surfid", "robot", "source", "meta", "notes", "session"}
    assert md["source"]["sha256"] == "ab" * 32
    assert md["source"]["path"] == "lab/run_017.log"
    assert json.loads(md["notes"]["json"])[0]["line"] == 412
    assert md["meta"] == {"started": "2000-10-03T10:15:00", "h": "0.005"}
    assert json.loads(md["session"]["invalid_ranges"]) == [[7, 8], [9, 10]]


def test_robot_description_is_recorded(written, robot):
    _, meta = read_session(written[0])
    assert meta.robot_name == "irb2000"
    assert meta.robot_toml == robot.toml_text and "gear_ratios" in meta.robot_toml


# ---------------------------------------------------------------------------
# time origin


@pytest.mark.parametrize(
    ("meta", "t0", "origin"),
    [
        ({"started": "2000-10-03T10:15:00"}, 0.0, 970568100 * 10**9),
        ({"started": "2000-10-03T12:15:00+02:00"}, 0.0, 970568100 * 10**9),
        (
            {"time_origin_ns": "123456789", "started": "2000-10-03T10:15:00"},
            0.0,
            123456789,
        ),
        ({}, 0.0, 0),
        ({}, -2.5, 3 * 10**9),  # whole seconds making every stamp non-negative
    ],
)
def test_time_origin(tmp_path, robot, rng, meta, t0, origin):
    log = make_log(rng, n=20, t0=t0, meta=meta)
    write_session(log, tmp_path / "o.mcap", robot)
    back, m = read_session(tmp_path / "o.mcap")
    assert m.time_origin_ns == origin
    assert_allclose(back.t, log.t, atol=1e-9)


def test_unrepresentable_stamps_are_rejected(tmp_path, robot, rng):
    log = make_log(rng, n=20, t0=-100.0, meta={"started": "1970-01-01T00:00:10"})
    with pytest.raises(ValueError, match="outside ROS time"):
        write_session(log, tmp_path / "x.mcap", robot)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------
# writing: atomic, validated


def test_failed_write_leaves_the_old_file_and_no_temporary(
    tmp_path, robot, rng, monkeypatch
):
    import surfid.io.session_write as sw  # the writer's constants live there

    target = tmp_path / "keep.mcap"
    target.write_bytes(b"old contents")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(sw, "_write_mcap", boom)
    with pytest.raises(OSError, match="disk full"):
        write_session(make_log(rng, n=10), target, robot)
    assert target.read_bytes() == b"old contents"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.mcap"]


def test_written_file_has_ordinary_permissions(tmp_path, robot, rng):
    write_session(make_log(rng, n=10), tmp_path / "p.mcap", robot)
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "p.mcap").stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"/wrench_raw": ([0.0], [[0] * 6], "sensor")}, "not one of"),
        ({"no_slash": ([0.0], [[0] * 6], "sensor")}, "starting with '/'"),
        ({"/c": ([0.0, 0.0], [[0] * 6] * 2, "sensor")}, "strictly increasing"),
        ({"/c": ([0.0], [[0] * 5], "sensor")}, r"expected shape \(1, 6\)"),
        ({"/c": ([0.0], [[0] * 6], "")}, "frame_id"),
        ({"/c": ([0.0], [[0] * 6])}, r"expected \(t, wrench, frame_id\)"),
    ],
)
def test_bad_extra_topics_are_rejected(tmp_path, robot, rng, extra, match):
    with pytest.raises(ValueError, match=match):
        write_session(
            make_log(rng, n=10), tmp_path / "x.mcap", robot, extra_topics=extra
        )


def test_wrench_series_accepted_directly(tmp_path, robot, rng):
    log = make_log(rng, n=10, nan=False)
    series = WrenchSeries(t=log.t, wrench=np.ones((10, 6)), frame_id="tcp")
    write_session(
        log, tmp_path / "w.mcap", robot, extra_topics={"/wrench_contact": series}
    )
    _, meta = read_session(tmp_path / "w.mcap")
    assert meta.extra_topics["/wrench_contact"].frame_id == "tcp"


def test_unknown_compression_rejected(tmp_path, robot, rng):
    with pytest.raises(ValueError, match="compression"):
        write_session(
            make_log(rng, n=5), tmp_path / "x.mcap", robot, compression="gzip"
        )


# ---------------------------------------------------------------------------
# reader interface


def test_sniff(written, tmp_path):
    head = written[0].read_bytes()[:65536]
    assert sniff(head, written[0])
    assert not sniff(b"% Exc_handler log\n0 1 2\n", tmp_path)
    assert not sniff(head.replace(b"surfid-session/", b"someone-else/"), tmp_path)
    assert not sniff(b"\x89MCAP0\r\n\x01", tmp_path)


def test_read_interface_adds_a_note_and_maps_joints_by_name(written, robot):
    path, log, _ = written
    [got] = read(path, robot, ReadOptions())
    assert got.notes[:-1] == log.notes
    assert (
        got.notes[-1].kind == "info" and "surfid session file" in got.notes[-1].message
    )
    reordered = dataclasses.replace(
        robot, joint_names=tuple(reversed(robot.joint_names)), toml_text=""
    )
    [rev] = read(path, reordered, ReadOptions())
    assert_array_equal(rev.q, log.q[:, ::-1])
    other = dataclasses.replace(robot, joint_names=tuple(f"j{i}" for i in range(6)))
    with pytest.raises(LogFormatError, match=r"joint names .* do not match robot"):
        read(path, other, ReadOptions())


def test_registry_prefers_session_over_plain_mcap(written):
    from surfid.io import detect_format

    assert detect_format(written[0]) == "session"


# ---------------------------------------------------------------------------
# bad inputs: a clear LogFormatError naming the file, never another exception


def test_foreign_mcap_is_redirected_to_the_bag_reader(tmp_path):
    from mcap_ros2.writer import Writer

    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as f:
        Writer(f).finish()
    with pytest.raises(LogFormatError, match=r"foreign\.mcap: .*--format mcap"):
        read_session(path)


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"", "expected an MCAP session file"),
        (b"% Exc_handler log\n0 1 2\n", "expected an MCAP session file"),
        (b"\x00\xff" * 500, "expected an MCAP session file"),
    ],
)
def test_garbage_files(tmp_path, content, match):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogFormatError, match=match) as info:
        read_session(path)
    assert str(path) in str(info.value)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(LogFormatError, match="cannot read the file"):
        read_session(tmp_path / "nope.mcap")
    with pytest.raises(LogFormatError, match="got a directory"):
        read_session(tmp_path)


def test_truncated_session(written, tmp_path):
    # cut short: recovered up to the last complete sample with a warning, refused
    # with strict=True; cut inside the header: nothing to recover
    # (tests/io/test_truncated.py has the cuts at 10/50/90/99 % and mid-record)
    data = written[0].read_bytes()
    path = tmp_path / "cut30.mcap"
    path.write_bytes(data[:30])
    with pytest.raises(LogFormatError, match=r"truncated: it ends at byte 30, inside the "
                                             r"MCAP header; nothing to recover"):
        read_session(path)
    for cut in (len(data) // 2, len(data) - 10):
        path = tmp_path / f"cut{cut}.mcap"
        path.write_bytes(data[:cut])
        with pytest.raises(LogFormatError, match=r"cut short \(no summary or footer\): "
                                                 r"readable up to byte \d+ of " + str(cut)):
            read_session(path, strict=True)
    # the middle of this small file's only chunk: no zstd block is complete
    with pytest.raises(LogFormatError, match=r"chunk record of \d+ bytes cut short; .*no "
                                             r"complete sample \(of 240\) before that"):
        read_session(tmp_path / f"cut{len(data) // 2}.mcap")
    # in the summary: every sample is there
    log, meta = read_session(tmp_path / f"cut{len(data) - 10}.mcap")
    assert_same_log(log, dataclasses.replace(written[1], notes=log.notes))
    assert meta.recovery and meta.recovery in log.notes[-1].message
    assert log.notes[-1].kind == "warning" and "recovered 240 of 240 samples" in meta.recovery


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(data=st.one_of(garbage, mcap_like))
def test_fuzzed_bytes_raise_log_format_error(tmp_path, data):
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(data)
    with pytest.raises(LogFormatError):
        read_session(path)


@settings(
    max_examples=80,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(changes=damage, cut=st.one_of(st.none(), st.floats(0, 1)))
def test_damaged_session_reads_or_raises_log_format_error(
    written, tmp_path, changes, cut
):
    data = bytearray(written[0].read_bytes())
    for where, xor in changes:
        data[int(where * len(data))] ^= xor
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    try:
        log, _ = read_session(path)
    except LogFormatError as err:
        assert str(path) in str(err)
    else:
        assert isinstance(log, ProbeLog)


# ---------------------------------------------------------------------------
# helpers


@given(v=unit_quaternions)
def test_quaternion_from_matrix_recovers_the_rotation(v):
    x, y, z, w = np.asarray(v) / np.linalg.norm(v)
    r = _matrix(x, y, z, w)
    q = _quaternion_from_matrix(r[None])[0]
    assert q[3] >= 0
    assert_allclose(_matrix(*q), r, atol=1e-12)
    assert abs(abs(np.dot(q, [x, y, z, w])) - 1) < 1e-12


def test_docs_describe_every_topic_and_metadata_record():
    doc = (Path(__file__).resolve().parents[1] / "docs" / "session-file.md").read_text()
    for word in (
        *JOINT_TOPICS,
        "/tf",
        "/tf_static",
        "/wrench_contact",
        "invalid_ranges",
        "time_origin_ns",
        "Foxglove",
        "PlotJuggler",
        "rosbags",
    ):
        assert word in doc, word


def test_reads_sessions_with_the_constant_transforms_on_tf(tmp_path, robot, rng):
    # files written before /tf_static existed repeat all three edges in every /tf
    import surfid.io.session_write as sf
    from surfid.io.mcap_records import Topic, _tf_layout, pose7

    log = make_log(rng, n=50)
    union = 10**18 + np.round(log.t * 1e9).astype(np.int64)
    rows = np.arange(log.n)
    topics = [
        tp
        for tp in sf._topics(log, robot, rows, union, {}, {})
        if tp.name not in ("/tf", "/tf_static")
    ]
    ok = np.all(np.isfinite(log.q), axis=1)
    edges = [
        ("base", "flange", np.zeros(7)),
        ("flange", "sensor", pose7(robot.sensor.sensor2flange()[None])[0]),
        ("sensor", "tcp", np.array([0, 0, robot.tool.free_length, 0, 0, 0, 1.0])),
    ]
    poses = pose7(forward_kinematics(robot, log.q[ok]))
    topics.append(
        Topic(
            "/tf",
            "tf2_msgs/msg/TFMessage",
            _tf_layout(edges),
            rows[ok],
            {"tf0_pose": poses},
            stamps=("tf0", "tf1", "tf2"),
        )
    )
    meta = sf._metadata(log, robot, None, 10**18, "meta time_origin_ns", {})
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        sf._write_mcap(
            f,
            topics,
            union,
            meta,
            "zstd",
            library=sf.LIBRARY,
            schemas=sf.SCHEMAS,
            chunk_bytes=4096,
            zstd_level=1,
        )
    back, meta_back = read_session(path)
    assert meta_back.fast_path
    assert_same_log(back, log)
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as reader:
        tf = [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages()
            if c.topic == "/tf"
        ]
    assert len(tf) == ok.sum() and all(len(m.transforms) == 3 for m in tf)


# ---------------------------------------------------------------------------
# metadata only


def test_read_session_meta_matches_the_full_read(written):
    from surfid.io.session_file import read_session_meta

    path, _, _ = written
    _, full = read_session(path)
    meta = read_session_meta(path)
    for name in ("path", "format_version", "surfid_version", "library", "robot_name",
                 "robot_source", "robot_toml", "joint_names", "time_origin_ns"):
        assert getattr(meta, name) == getattr(full, name), name
    assert dict(meta.reader_options) == dict(full.reader_options)
    assert dict(meta.topics) == {} and dict(meta.extra_topics) == {}


def test_read_session_meta_reads_no_sample(written, tmp_path):
    """The samples may be damaged, or missing (a file cut short): the metadata still reads."""
    from surfid.io.session_file import read_session_meta

    path, _, _ = written
    data = path.read_bytes()
    first_chunk = data.index(b"zstd") - 40  # well inside the first chunk's record head
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: first_chunk + 50])
    with pytest.raises(LogFormatError):
        read_session(cut, strict=True)
    assert read_session_meta(cut).robot_toml == read_session_meta(path).robot_toml


@pytest.mark.parametrize("content", [b"", b"% Exc_handler log\n0 1 2\n", b"\x89MCAP0\r\n"])
def test_read_session_meta_refuses_what_is_not_a_session(tmp_path, content):
    from surfid.io.session_file import read_session_meta

    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    with pytest.raises(LogFormatError, match=str(p)):
        read_session_meta(p)
