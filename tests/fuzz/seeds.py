"""Seed inputs of the fuzz suite: small excerpts of every supported format.

Every seed is derived at run time, deterministically, from ``sample_logs/``
(text excerpts cut from the bundled logs, byte for byte) or through surfid's
own writers (the MAT-file, the session file) and ``mcap_ros2``'s writer (the
ROS 2 bag), so one CLI run on a seed takes well under a second. A
:class:`Seed` holds bytes only; :func:`seeds` builds them once per process.

- ``exc``: Exc_handler text, ``t q f m``; the thesis cylinder, 14.0-18.5 s (a lift-off
  and a re-approach);
- ``exc31``: Exc_handler text, all 31 columns; the sphere session, 11.5-13.5 s;
- ``sweep``: Exc_handler text; the payload sweep, every 8th sample (40 ms), all poses;
- ``mat``: MAT-file v5; the thesis plane, 18-23 s, written by ``surfid.io.mat.write``;
- ``plog``: Palsjo, force at 1 kHz; the plane touch, 6.0-9.2 s;
- ``session``: surfid session MCAP; the ``exc`` seed through ``write_session``;
- ``ros2``: ROS 2 MCAP bag; the ``exc`` seed as JointState + WrenchStamped, 16 KiB
  chunks;
- ``bag``: rosbag2 folder; ``metadata.yaml`` and the ``ros2`` bag.
"""

from __future__ import annotations

import functools
import io
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
SAMPLES = REPO / "sample_logs"

JOINT_STATE_DEF = """std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

WRENCH_DEF = """std_msgs/Header header
geometry_msgs/Wrench wrench
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Wrench
geometry_msgs/Vector3 force
geometry_msgs/Vector3 torque
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""

BAG_T0_NS = 1_700_000_000 * 10**9
"""Stamp of the first message of the ROS 2 seed bags (2023-11-14)."""

METADATA_YAML = """rosbag2_bagfile_information:
  version: 5
  storage_identifier: mcap
  relative_file_paths:
    - bag_0.mcap
  duration:
    nanoseconds: {duration}
  starting_time:
    nanoseconds_since_epoch: {start}
  message_count: {count}
  topics_with_message_count:
    - topic_metadata:
        name: /joint_states
        type: sensor_msgs/msg/JointState
        serialization_format: cdr
        offered_qos_profiles: ""
      message_count: {n}
    - topic_metadata:
        name: /wrench
        type: geometry_msgs/msg/WrenchStamped
        serialization_format: cdr
        offered_qos_profiles: ""
      message_count: {n}
  compression_format: ""
  compression_mode: ""
"""


@dataclass(frozen=True, slots=True, kw_only=True)
class Seed:
    """A valid input: its files (relative path -> bytes) and what it is.

    Attributes
    ----------
    name : str
        Key in :func:`seeds`.
    kind : {"text", "mat", "mcap", "bag"}
        Which mutators apply.
    fmt : str
        surfid format name (``surfid info`` reports it).
    main : str
        The file (or, for ``bag``, the folder) given to the command.
    files : dict
        Relative path -> bytes; for a bag, paths inside the folder ``main``.
    text_format : str
        ``"exc"`` or ``"plog"`` for text seeds (where the time column is).
    """

    name: str
    kind: str
    fmt: str
    main: str
    files: dict[str, bytes] = field(default_factory=dict)
    text_format: str = ""

    @property
    def size(self) -> int:
        """Bytes of all its files."""
        return sum(len(b) for b in self.files.values())


def _text_excerpt(
    path: Path, t0: float, t1: float, *, time_col: int, every: int = 1, header_edit=None
) -> bytes:
    """Header lines and the data lines with ``t0 <= t < t1`` (every ``every``-th)."""
    lines = path.read_bytes().splitlines(keepends=True)
    head, data = [], []
    for line in lines:
        if line.startswith((b"%", b"#")):
            head.append(line)
            continue
        t = float(line.split()[time_col])
        if t0 <= t < t1:
            data.append(line)
    if header_edit is not None:
        head = [header_edit(h) for h in head]
    return b"".join(head + data[::every])


def _robot():
    from surfid.robot import load_robot

    return load_robot("irb2000")


def _read(data: bytes, name: str):
    from surfid.io import read_log

    with tempfile.TemporaryDirectory(prefix="surfid-fuzz-seed-") as d:
        p = Path(d) / name
        p.write_bytes(data)
        [log] = read_log(p, _robot())
    return log


def _mat_bytes(exc_log) -> bytes:
    from surfid.io.mat import write

    with tempfile.TemporaryDirectory(prefix="surfid-fuzz-seed-") as d:
        p = Path(d) / "plane.mat"
        write(exc_log, p, _robot())
        return p.read_bytes()


def _session_bytes(log) -> bytes:
    from surfid.io.session_file import write_session

    with tempfile.TemporaryDirectory(prefix="surfid-fuzz-seed-") as d:
        p = Path(d) / "session.mcap"
        write_session(log, p, _robot())
        return p.read_bytes()


def ros2_bag_bytes(t, q, w, *, frame: str = "sensor", chunk_size: int = 16384) -> bytes:
    """A ROS 2 MCAP bag: ``/joint_states`` (t [s], q (n, 6) rad) and ``/wrench`` (n, 6).

    Stamps are ``BAG_T0_NS + t`` (clipped to what a ROS ``Time`` can hold, so
    any float array can be written); non-finite stamps become 0.
    """
    from mcap_ros2.writer import Writer

    names = list(_robot().joint_names)
    t = np.asarray(t, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        ns = np.where(np.isfinite(t), t * 1e9, 0.0)
        ns = np.clip(BAG_T0_NS + ns, 0, (2**31 - 1) * 10**9)
    stamps = [int(x) for x in ns]
    buf = io.BytesIO()
    writer = Writer(buf, chunk_size=chunk_size)
    js = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF)
    ws = writer.register_msgdef("geometry_msgs/msg/WrenchStamped", WRENCH_DEF)
    for k, stamp in enumerate(stamps):
        hdr = {"stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9}}
        writer.write_message(
            "/joint_states",
            js,
            {
                "header": {**hdr, "frame_id": ""},
                "name": names,
                "position": [float(x) for x in q[k]],
                "velocity": [],
                "effort": [],
            },
            log_time=stamp,
            publish_time=stamp,
        )
        writer.write_message(
            "/wrench",
            ws,
            {
                "header": {**hdr, "frame_id": frame},
                "wrench": {
                    "force": dict(zip("xyz", map(float, w[k, :3]), strict=True)),
                    "torque": dict(zip("xyz", map(float, w[k, 3:]), strict=True)),
                },
            },
            log_time=stamp,
            publish_time=stamp,
        )
    writer.finish()
    return buf.getvalue()


def bag_metadata(n: int, duration_s: float) -> bytes:
    """``metadata.yaml`` of a rosbag2 folder holding ``bag_0.mcap`` with ``n`` pairs."""
    return METADATA_YAML.format(
        duration=int(duration_s * 1e9), start=BAG_T0_NS, count=2 * n, n=n
    ).encode()


@functools.cache
def seeds() -> dict[str, Seed]:
    """Every seed, built once per process (about half a second)."""
    out: dict[str, Seed] = {}
    exc = _text_excerpt(SAMPLES / "thesis_cylinder.txt", 14.0, 18.5, time_col=0)
    out["exc"] = Seed(
        name="exc",
        kind="text",
        fmt="exc",
        main="cylinder.txt",
        files={"cylinder.txt": exc},
        text_format="exc",
    )
    out["exc31"] = Seed(
        name="exc31",
        kind="text",
        fmt="exc",
        main="sphere.txt",
        text_format="exc",
        files={
            "sphere.txt": _text_excerpt(SAMPLES / "sphere.txt", 11.5, 13.5, time_col=0)
        },
    )
    sweep = _text_excerpt(
        SAMPLES / "q5_sweep.txt",
        0.0,
        1e9,
        time_col=0,
        every=8,
        header_edit=lambda h: b"% h: 0.04\n" if h.startswith(b"% h:") else h,
    )
    out["sweep"] = Seed(
        name="sweep",
        kind="text",
        fmt="exc",
        main="q5_sweep.txt",
        files={"q5_sweep.txt": sweep},
        text_format="exc",
    )
    plane_mat = SAMPLES / "thesis_plane.mat"
    from surfid.io import read_log

    [plane] = read_log(plane_mat, _robot())
    keep = (plane.t >= 18.0) & (plane.t < 23.0)
    out["mat"] = Seed(
        name="mat",
        kind="mat",
        fmt="mat",
        main="plane.mat",
        files={"plane.mat": _mat_bytes(plane.select(keep))},
    )
    out["plog"] = Seed(
        name="plog",
        kind="text",
        fmt="plog",
        main="touch.plog",
        text_format="plog",
        files={
            "touch.plog": _text_excerpt(
                SAMPLES / "plane_touch.plog", 6.0, 9.2, time_col=1
            )
        },
    )
    log = _read(exc, "cylinder.txt")
    out["session"] = Seed(
        name="session",
        kind="mcap",
        fmt="session",
        main="session.mcap",
        files={"session.mcap": _session_bytes(log)},
    )
    bag = ros2_bag_bytes(log.t, log.q, log.wrench)
    out["ros2"] = Seed(
        name="ros2",
        kind="mcap",
        fmt="mcap",
        main="probe.mcap",
        files={"probe.mcap": bag},
    )
    out["bag"] = Seed(
        name="bag",
        kind="bag",
        fmt="mcap",
        main="rosbag2_probe",
        files={"metadata.yaml": bag_metadata(log.n, log.duration), "bag_0.mcap": bag},
    )
    return out


def seed_arrays(name: str):
    """(t, q, wrench) in SI of a seed (for the ROS 2 mutators that rebuild a bag)."""
    return _seed_arrays()[name]


@functools.cache
def _seed_arrays():
    log = _read(seeds()["exc"].files["cylinder.txt"], "cylinder.txt")
    arrays = (np.array(log.t), np.array(log.q), np.array(log.wrench))
    return {"ros2": arrays, "bag": arrays}


__all__ = [
    "BAG_T0_NS",
    "Seed",
    "bag_metadata",
    "ros2_bag_bytes",
    "seed_arrays",
    "seeds",
]
