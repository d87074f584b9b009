"""ROS 2 MCAP bags: joint names, wrench frames, alignment, bag folders, bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from surfid.errors import LogFormatError
from surfid.io import detect_format, read_log
from surfid.io.base import ReadOptions
from surfid.io.records import ProbeLog
from surfid.io.ros2 import read, sniff
from surfid.robot import forward_kinematics

# strategies
garbage = st.binary(max_size=2048)
mcap_like = st.binary(max_size=2048).map(lambda b: b"\x89MCAP0\r\n" + b)

SEP = "=" * 80 + "\n"
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
VECTOR3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
JOINT_STATE_DEF = (
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
    "float64[] effort\n" + SEP + HEADER + SEP + TIME
)
WRENCH_DEF = (
    "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n"
    + SEP
    + HEADER
    + SEP
    + TIME
    + SEP
    + "MSG: geometry_msgs/Wrench\ngeometry_msgs/Vector3 force\ngeometry_msgs/Vector3 "
    "torque\n" + SEP + VECTOR3
)
T0 = 1_700_000_000 * 10**9
NAMES = [f"joint_{i}" for i in range(1, 7)]


def stamp(ns: int) -> dict:
    return {"sec": ns // 10**9, "nanosec": ns % 10**9}


def write_bag(
    path: Path,
    *,
    joints=None,
    wrenches=None,
    names=NAMES,
    frame="sensor",
    joint_topic="/joint_states",
    wrench_topic="/wrench",
    extra_topics=(),
    zero_stamps=False,
    velocity=False,
) -> None:
    """A foreign bag written with mcap_ros2's writer.

    ``joints`` is (t [s], q (n, k)); ``wrenches`` is (t [s], w (m, 6)).
    """
    from mcap_ros2.writer import Writer

    msgs = []
    if joints is not None:
        for t, q in zip(*joints, strict=True):
            ns = T0 + round(t * 1e9)
            msgs.append(
                (
                    ns,
                    joint_topic,
                    "js",
                    {
                        "header": {
                            "stamp": stamp(0 if zero_stamps else ns),
                            "frame_id": "",
                        },
                        "name": list(names),
                        "position": list(q),
                        "velocity": list(q * 2) if velocity else [],
                        "effort": [],
                    },
                )
            )
    if wrenches is not None:
        for t, w in zip(*wrenches, strict=True):
            ns = T0 + round(t * 1e9)
            msgs.append(
                (
                    ns,
                    wrench_topic,
                    "ws",
                    {
                        "header": {
                            "stamp": stamp(0 if zero_stamps else ns),
                            "frame_id": frame,
                        },
                        "wrench": {
                            "force": dict(zip("xyz", w[:3], strict=True)),
                            "torque": dict(zip("xyz", w[3:], strict=True)),
                        },
                    },
                )
            )
    for topic, kind in extra_topics:
        msgs.append(
            (
                T0,
                topic,
                kind,
                {
                    "header": {"stamp": stamp(T0), "frame_id": ""},
                    "name": ["a"],
                    "position": [0.0],
                    "velocity": [],
                    "effort": [],
                }
                if kind == "js"
                else {
                    "header": {"stamp": stamp(T0), "frame_id": "sensor"},
                    "wrench": {
                        "force": {"x": 0.0, "y": 0.0, "z": 0.0},
                        "torque": {"x": 0.0, "y": 0.0, "z": 0.0},
                    },
                },
            )
        )
    msgs.sort(key=lambda m: m[0])
    with open(path, "wb") as f:
        writer = Writer(f)
        schemas = {
            "js": writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF),
            "ws": writer.register_msgdef("geometry_msgs/msg/WrenchStamped", WRENCH_DEF),
        }
        for ns, topic, kind, msg in msgs:
            writer.write_message(
                topic, schemas[kind], msg, log_time=ns, publish_time=ns
            )
        writer.finish()


def joints_and_wrench(n=100, rate_j=200.0, rate_w=200.0, rng=None):
    tj = np.arange(n) / rate_j
    q = np.radians([0, 10, 5, 90, 80, 3]) + np.linspace(0, 0.1, n)[:, None]
    m = round(n * rate_w / rate_j)
    tw = np.arange(m) / rate_w
    w = np.column_stack(
        [np.sin(tw), np.cos(tw), -4 + 0 * tw, 0.1 * tw, 0.2 + 0 * tw, tw * 0]
    )
    return (tj, q), (tw, w)


# ---------------------------------------------------------------------------
# joints and wrench


def test_reads_a_foreign_bag(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench()
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w))
    assert detect_format(tmp_path / "b.mcap") == "mcap"
    [log] = read_log(tmp_path / "b.mcap", robot)
    assert log.format == "mcap" and log.n == 100 and log.valid.all()
    assert_allclose(log.t, tj, atol=1e-9)
    assert_allclose(log.q, q, atol=1e-15)
    assert_allclose(log.wrench, w, atol=1e-12)
    assert log.meta["time_origin_ns"] == str(T0)
    assert (
        log.meta["joint_topic"] == "/joint_states"
        and log.meta["wrench_topic"] == "/wrench"
    )
    assert log.tau is None and log.qd is None
    assert len(log.source_sha256) == 64


def test_joints_are_mapped_by_name(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=20)
    order = [2, 0, 6, 1, 5, 4, 3]  # shuffled, with an extra "gripper" joint
    names = [[*NAMES, "gripper"][i] for i in order]
    q7 = np.column_stack([q, np.full(20, 0.5)])[:, order]
    write_bag(
        tmp_path / "b.mcap",
        joints=(tj, q7),
        wrenches=(tw, w),
        names=names,
        velocity=True,
    )
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions())
    assert_allclose(log.q, q, atol=1e-15)
    assert_allclose(log.qd, 2 * q, atol=1e-15)


def test_missing_joint_is_a_clear_error(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=5)
    write_bag(
        tmp_path / "b.mcap", joints=(tj, q[:, :5]), wrenches=(tw, w), names=NAMES[:5]
    )
    with pytest.raises(
        LogFormatError,
        match=r"b\.mcap: topic /joint_states, message 0: joint 'joint_6' of "
        r"robot 'irb2000' missing",
    ):
        read(tmp_path / "b.mcap", robot, ReadOptions())


@pytest.mark.parametrize("frame", ["flange", "tool0", "/tool0"])
def test_wrench_in_the_flange_frame_is_moved_to_s(tmp_path, robot, frame):
    # an offset sensor, so moments change too; independent: M_S = R^T (M_F - o x F)
    offset = np.array([0.01, -0.02, 0.05])
    cell = dataclasses.replace(
        robot, sensor=dataclasses.replace(robot.sensor, offset=offset)
    )
    (tj, q), (tw, w) = joints_and_wrench(n=10)
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w), frame=frame)
    [log] = read(tmp_path / "b.mcap", cell, ReadOptions())
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    r_s2f = np.array(
        [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    )  # S = flange rotated +45 deg about z
    f_s = w[:, :3] @ r_s2f  # R^T f, row-wise
    m_s = (w[:, 3:] - np.cross(offset, w[:, :3])) @ r_s2f
    assert_allclose(log.wrench, np.column_stack([f_s, m_s]), atol=1e-12)
    assert any(f"frame {frame!r} transformed into S" in n.message for n in log.notes)


def test_wrench_at_the_tcp_is_moved_to_s(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=10)
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w), frame="tcp")
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions())
    lever = np.array([0.0, 0.0, robot.tool.free_length])  # tcp origin in S
    assert_allclose(log.wrench[:, :3], w[:, :3], atol=1e-12)
    assert_allclose(log.wrench[:, 3:], w[:, 3:] + np.cross(lever, w[:, :3]), atol=1e-12)


def test_wrench_in_the_base_frame_uses_the_kinematics(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=10)
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w), frame="base_link")
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions())
    s2b = forward_kinematics(robot, q, "sensor")
    r, p = s2b[:, :3, :3], s2b[:, :3, 3]
    f_s = np.einsum("nji,nj->ni", r, w[:, :3])
    m_s = np.einsum("nji,nj->ni", r, w[:, 3:] - np.cross(p, w[:, :3]))
    assert_allclose(log.wrench, np.column_stack([f_s, m_s]), atol=1e-9)


def test_unknown_wrench_frame_is_a_clear_error(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=5)
    write_bag(
        tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w), frame="camera_link"
    )
    with pytest.raises(
        LogFormatError,
        match=r"topic /wrench: frame_id 'camera_link' is not a known frame: "
        r"expected one of sensor",
    ):
        read(tmp_path / "b.mcap", robot, ReadOptions())


# ---------------------------------------------------------------------------
# alignment


def test_faster_wrench_is_low_passed_then_interpolated(tmp_path, robot):
    (tj, q), _ = joints_and_wrench(n=400)  # 2 s at 200 Hz
    tw = np.arange(2000) / 1000.0  # 1 kHz
    slow = np.sin(2 * np.pi * 2.0 * tw)  # 2 Hz: kept
    fast = 0.5 * np.sin(
        2 * np.pi * 390.0 * tw
    )  # 390 Hz: would alias to 10 Hz at 200 Hz
    w = np.zeros((2000, 6))
    w[:, 2] = slow + fast
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w))
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions())
    inner = slice(20, -20)
    assert_allclose(
        log.wrench[inner, 2], np.sin(2 * np.pi * 2.0 * tj[inner]), atol=0.01
    )
    notes = [n.message for n in log.notes]
    assert any(
        "/wrench aligned: force at 1000 Hz put on the 200 Hz joint stamps: zero-phase "
        "Butterworth low-pass (order 4, cut-off 80 Hz" in m
        for m in notes
    ), notes


def test_slower_wrench_is_interpolated_linearly(tmp_path, robot):
    (tj, q), _ = joints_and_wrench(n=101)
    tw = np.arange(51) / 100.0  # 100 Hz ramp: linear interpolation is exact
    w = np.outer(tw, [1, 2, 3, 4, 5, 6])
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w))
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions())
    assert_allclose(log.wrench, np.outer(tj, [1, 2, 3, 4, 5, 6]), atol=1e-9)
    assert any(
        "no faster than the joints: linear interpolation" in n.message
        for n in log.notes
    )


def test_joint_samples_outside_the_wrench_span_or_in_gaps_are_invalid(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=100)
    keep = (tw > 0.05) & ((tw < 0.2) | (tw > 0.3))  # late start and a 100 ms hole
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw[keep], w[keep]))
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions())
    # wrench kept from 0.055 s to 0.195 s and from 0.305 s: joints between are invalid
    expect = (tj > 0.055 - 1e-9) & ((tj < 0.195 + 1e-9) | (tj > 0.305 - 1e-9))
    assert_array_equal(log.valid, expect)
    assert np.all(np.isnan(log.wrench[~log.valid]))
    assert any(
        n.kind == "warning" and "outside the /wrench time span" in n.message
        for n in log.notes
    )
    assert any(n.kind == "invalid" for n in log.notes)


def test_nan_wrench_samples_are_not_interpolated_over(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=40)
    w = w.copy()
    w[10, 2] = np.nan  # at a joint stamp
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w))
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions())
    assert_array_equal(np.flatnonzero(~log.valid), [10])
    tw2 = np.arange(80) / 400.0 + 0.00125  # 400 Hz, stamps between the joint stamps
    w2 = np.ones((80, 6))
    w2[20, 0] = np.inf  # between joint samples 10 and 11
    write_bag(tmp_path / "c.mcap", joints=(tj, q), wrenches=(tw2, w2))
    [log] = read(tmp_path / "c.mcap", robot, ReadOptions())
    # joint 0 (t = 0) is before the first wrench stamp; joint 10 (0.050 s) lies
    # between the wrench samples at 0.04875 s and 0.05125 s (the Inf one)
    assert_array_equal(np.flatnonzero(~log.valid), [0, 10])


def test_zero_header_stamps_fall_back_to_log_time(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=10)
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w), zero_stamps=True)
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions())
    assert_allclose(log.t, tj, atol=1e-9)
    assert any("zero header stamps" in n.message for n in log.notes)


def test_non_monotonic_joint_stamps(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=20)
    tj = tj.copy()
    tj[10] = tj[8]  # duplicate-ish step back
    write_bag(tmp_path / "b.mcap", joints=(tj, q), wrenches=(tw, w))
    with pytest.raises(LogFormatError, match="expected strictly increasing time"):
        read(tmp_path / "b.mcap", robot, ReadOptions())
    [log] = read(tmp_path / "b.mcap", robot, ReadOptions(time_repair="repair"))
    assert log.n == 19
    assert any(n.kind == "repair" for n in log.notes)


# ---------------------------------------------------------------------------
# topics, sessions, bag directories


def test_bag_split_over_two_files(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=40)
    bag = tmp_path / "split_bag"
    bag.mkdir()
    write_bag(
        bag / "split_bag_0.mcap", joints=(tj[:20], q[:20]), wrenches=(tw[:20], w[:20])
    )
    write_bag(
        bag / "split_bag_1.mcap", joints=(tj[20:], q[20:]), wrenches=(tw[20:], w[20:])
    )
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n"
        "  relative_file_paths:\n  - split_bag_0.mcap\n  - split_bag_1.mcap\n"
        "  files:\n  - path: split_bag_0.mcap\n  - path: split_bag_1.mcap\n"
    )
    [log] = read(bag, robot, ReadOptions())
    assert_allclose(log.t, tj, atol=1e-9)
    assert_allclose(log.q, q, atol=1e-15)
    assert log.valid.all()


def test_topic_choice_and_errors(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=5)
    write_bag(tmp_path / "nojs.mcap", wrenches=(tw, w))
    with pytest.raises(
        LogFormatError,
        match=r"no sensor_msgs/msg/JointState topic: expected "
        r"one; found /wrench \(geometry_msgs",
    ):
        read(tmp_path / "nojs.mcap", robot, ReadOptions())
    write_bag(tmp_path / "now.mcap", joints=(tj, q))
    with pytest.raises(
        LogFormatError, match="no geometry_msgs/msg/WrenchStamped topic"
    ):
        read(tmp_path / "now.mcap", robot, ReadOptions())
    write_bag(
        tmp_path / "two.mcap",
        joints=(tj, q),
        wrenches=(tw, w),
        wrench_topic="/ft_a",
        extra_topics=[("/ft_b", "ws")],
    )
    with pytest.raises(
        LogFormatError,
        match=r"several geometry_msgs/msg/WrenchStamped topics "
        r"\(/ft_a, /ft_b\)",
    ):
        read(tmp_path / "two.mcap", robot, ReadOptions())
    write_bag(
        tmp_path / "pref.mcap",
        joints=(tj, q),
        wrenches=(tw, w),
        wrench_topic="/wrench_raw",
        extra_topics=[("/ft_b", "ws")],
    )
    [log] = read(tmp_path / "pref.mcap", robot, ReadOptions())
    assert log.meta["wrench_topic"] == "/wrench_raw"


def test_a_surfid_session_reads_as_a_ros2_bag(tmp_path, robot):
    from surfid.io.session_file import write_session

    rng = np.random.default_rng(5)
    n = 60
    t = np.arange(n) * 0.005
    q = rng.normal(size=(n, 6)) * 0.1
    src = ProbeLog(
        t=t,
        q=q,
        wrench=rng.normal(size=(n, 6)),
        q_ref=q + 0.01,
        qd=rng.normal(size=(n, 6)),
        tau=rng.normal(size=(n, 6)),
        meta={"started": "2000-10-03T10:15:00"},
    )
    write_session(src, tmp_path / "s.mcap", robot)
    [log] = read(tmp_path / "s.mcap", robot, ReadOptions())
    assert_allclose(log.t, t, atol=1e-9)
    for name in (
        "q",
        "wrench",
        "q_ref",
        "qd",
        "tau",
    ):  # tau: efforts of a surfid session
        assert_array_equal(getattr(log, name), getattr(src, name), err_msg=name)
    assert log.meta["time_origin_ns"] == str(970568100 * 10**9)


def test_bag_directory(tmp_path, robot):
    (tj, q), (tw, w) = joints_and_wrench(n=30)
    bag = tmp_path / "rosbag2_2024"
    bag.mkdir()
    write_bag(bag / "rosbag2_2024_0.mcap", joints=(tj, q), wrenches=(tw, w))
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
        "  relative_file_paths:\n    - rosbag2_2024_0.mcap\n  duration:\n"
        "    nanoseconds: 145000000\n"
    )
    assert sniff(b"", bag)
    assert detect_format(bag) == "mcap"
    [log] = read_log(bag, robot)
    assert log.n == 30 and log.source == str(bag)
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n"
        "  relative_file_paths:\n  - x.db3\n"
    )
    with pytest.raises(
        LogFormatError, match="bag storage is 'sqlite3': expected 'mcap'"
    ):
        read(bag, robot, ReadOptions())
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  storage_identifier: mcap\n"
        "  relative_file_paths:\n  - gone.mcap\n"
    )
    with pytest.raises(LogFormatError, match="bag files missing"):
        read(bag, robot, ReadOptions())


# ---------------------------------------------------------------------------
# bad input: LogFormatError naming the file, never another exception


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"", "expected an MCAP file"),
        (b"hello world\n", "expected an MCAP file"),
        (b"\x89MCAP0\r\n" + b"\x00" * 40, "damaged or not a ROS 2 MCAP file"),
    ],
)
def test_garbage(tmp_path, robot, content, match):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogFormatError, match=match) as info:
        read(path, robot, ReadOptions())
    assert str(path) in str(info.value)


def test_sniff_rejects_text(tmp_path):
    assert not sniff(b"% Exc_handler log\n", tmp_path / "x.txt")
    assert sniff(b"\x89MCAP0\r\n\x01", tmp_path / "x.mcap")


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(data=st.one_of(garbage, mcap_like))
def test_fuzzed_bytes_raise_log_format_error(tmp_path, robot, data):
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(data)
    with pytest.raises(LogFormatError):
        read(path, robot, ReadOptions())


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    changes=st.lists(
        st.tuples(st.floats(0, 1, exclude_max=True), st.integers(1, 255)),
        min_size=1,
        max_size=4,
    ),
    cut=st.one_of(st.none(), st.floats(0, 1)),
)
def test_damaged_bag_reads_or_raises_log_format_error(
    tmp_path_factory, robot, changes, cut
):
    base = tmp_path_factory.getbasetemp() / "fuzz_bag_source.mcap"
    if not base.exists():
        (tj, q), (tw, w) = joints_and_wrench(n=20)
        write_bag(base, joints=(tj, q), wrenches=(tw, w))
    data = bytearray(base.read_bytes())
    for where, xor in changes:
        data[int(where * len(data))] ^= xor
    if cut is not None:
        data = data[: int(cut * len(data))]
    path = tmp_path_factory.getbasetemp() / "fuzz_bag.mcap"
    path.write_bytes(bytes(data))
    try:
        logs = read(path, robot, ReadOptions())
    except LogFormatError as err:
        assert str(path) in str(err)
    else:
        assert all(isinstance(x, ProbeLog) for x in logs)


def test_docs_page_exists():
    doc = Path(__file__).resolve().parents[2] / "docs" / "formats" / "ros2.md"
    text = doc.read_text()
    for word in ("JointState", "WrenchStamped", "tool0", "metadata.yaml", "low-pass"):
        assert word in text, word
