"""``scene.mcap``: the probing session and the identified surfaces for Foxglove / RViz.

An MCAP file with profile ``ros2``, ``ros2msg`` schemas and ``cdr`` messages
(encoded here, :class:`CdrWriter`, for the three message types written, and
stored with the ``mcap`` writer: zstd chunks of 1 MiB with CRCs), frames in the
robot base frame ``base``
(REP-103, metres):

==================  ==================================  ====================================
topic               type                                content
==================  ==================================  ====================================
``/tf_static``      ``tf2_msgs/msg/TFMessage``          ``flange -> sensor`` and one
                                                        ``base -> <surface>`` object frame
                                                        per identified surface
``/tf``             ``tf2_msgs/msg/TFMessage``          ``base -> flange`` and ``sensor ->
                                                        tcp`` (spring compression) at up to
                                                        :data:`TF_RATE_HZ`
``/contacts``       ``sensor_msgs/msg/PointCloud2``     every contact point: x, y, z,
                                                        normal_x/y/z (float32), surface
                                                        (int32, -1 = none), rgb
``/surfaces``       ``visualization_msgs/msg/           each primitive as a TRIANGLE_LIST
                    MarkerArray``                       bounded to the probed extent, plus a
                                                        CYLINDER or SPHERE marker, and the
                                                        TCP path (LINE_STRIP)
``/contact_forces`` ``visualization_msgs/msg/           ARROW markers: the contact force on
                    MarkerArray``                       the tool at up to
                                                        :data:`MAX_ARROWS` contact points
                                                        (length :data:`ARROW_M_PER_N` per N)
==================  ==================================  ====================================

Times: the log's time stamps (seconds from the start of the run) as ROS time
from the epoch; runs after the first follow the previous one with a 1 s gap.
Static topics and the marker arrays are stamped at the start. The message
definitions are those of ROS 2 Humble.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from surfid.fit.primitives import Cylinder, Sphere
from surfid.report import FitData
from surfid.report.mesh import colour
from surfid.report.scene_cdr import (  # noqa: F401 - re-exported
    ENCODERS,
    MARKER_ARRAY,
    POINT_CLOUD2,
    SCHEMAS,
    TF_MESSAGE,
    CdrWriter,
    encode_marker_array,
    encode_point_cloud2,
    encode_tf_message,
)
from surfid.transforms import quaternion_from_matrix

# visualization_msgs/Marker types and sensor_msgs/PointField data types
_ARROW, _SPHERE, _CYLINDER, _LINE_STRIP, _TRIANGLE_LIST = 0, 2, 3, 4, 11
_FLOAT32, _INT32 = 7, 5

__all__ = [
    "ARROW_M_PER_N",
    "MAX_ARROWS",
    "SCHEMAS",
    "TF_RATE_HZ",
    "TOPICS",
    "run_time_offsets",
    "write_scene",
]

TF_RATE_HZ = 25.0
"""Highest rate [Hz] of the dynamic ``/tf`` messages (enough to watch the arm move;
the contact points and forces are in full on their own topics)."""

MAX_ARROWS = 300
"""Most contact-force arrows drawn."""

ARROW_M_PER_N = 0.01
"""Arrow length per newton of contact force [m/N] (4 N -> 40 mm)."""

TOPICS = ("/tf_static", "/tf", "/contacts", "/surfaces", "/contact_forces")

class _SceneWriter:
    """An MCAP file of ROS 2 messages: ``ros2msg`` schemas, ``cdr`` channels."""

    def __init__(self, fh) -> None:
        from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

        from surfid import __version__

        self.mcap = Writer(fh, chunk_size=1024 * 1024, compression=CompressionType.ZSTD,
                           enable_crcs=True)
        self.mcap.start(profile="ros2", library=f"{LIBRARY_IDENTIFIER} surfid/{__version__}")
        self.schemas = {name: self.mcap.register_schema(name, "ros2msg", text.encode())
                        for name, text in SCHEMAS.items()}
        self.channels: dict[str, int] = {}

    def channel(self, topic: str, msgtype: str) -> int:
        if topic not in self.channels:
            self.channels[topic] = self.mcap.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self.schemas[msgtype])
        return self.channels[topic]

    def write(self, topic: str, msgtype: str, msg, ns: int, sequence: int = 0) -> None:
        data = msg if isinstance(msg, bytes) else ENCODERS[msgtype](msg)
        self.mcap.add_message(channel_id=self.channel(topic, msgtype), log_time=ns,
                              publish_time=ns, sequence=sequence, data=data)

    def finish(self) -> None:
        self.mcap.finish()


# --------------------------------------------------------------------------
# message builders (plain dicts for mcap_ros2's dynamic encoder)


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": int(ns // 1_000_000_000), "nanosec": int(ns % 1_000_000_000)}


def _header(ns: int, frame: str) -> dict[str, Any]:
    return {"stamp": _stamp(ns), "frame_id": frame}


def _quat(r: NDArray[np.float64]) -> dict[str, float]:
    x, y, z, w = quaternion_from_matrix(r)
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _transform(ns: int, parent: str, child: str, t: NDArray[np.float64]) -> dict[str, Any]:
    return {
        "header": _header(ns, parent),
        "child_frame_id": child,
        "transform": {
            "translation": {"x": float(t[0, 3]), "y": float(t[1, 3]), "z": float(t[2, 3])},
            "rotation": _quat(t[:3, :3]),
        },
    }


def _color(rgb, a: float = 1.0) -> dict[str, float]:
    return {"r": float(rgb[0]), "g": float(rgb[1]), "b": float(rgb[2]), "a": float(a)}


def _point(p) -> dict[str, float]:
    return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}


def _marker(ns: int, mtype: int, name: str, mid: int, *, pose=None, scale=(1.0, 1.0, 1.0),
            rgba=(0.5, 0.5, 0.5, 1.0), points=(), text: str = "") -> dict[str, Any]:
    if pose is None:  # the identity (its quaternion is exactly (0, 0, 0, 1))
        pose_msg = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                    "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    else:
        pose_msg = {"position": _point(pose[:3, 3]), "orientation": _quat(pose[:3, :3])}
    return {
        "header": _header(ns, "base"),
        "ns": name,
        "id": int(mid),
        "type": int(mtype),
        "action": 0,
        "pose": pose_msg,
        "scale": {"x": float(scale[0]), "y": float(scale[1]), "z": float(scale[2])},
        "color": _color(rgba[:3], rgba[3]),
        "lifetime": {"sec": 0, "nanosec": 0},
        "frame_locked": False,
        "points": np.asarray(points, dtype=np.float64).reshape(-1, 3),
        "colors": [],
        "texture_resource": "",
        "texture": {"header": _header(0, ""), "format": "", "data": b""},
        "uv_coordinates": [],
        "text": text,
        "mesh_resource": "",
        "mesh_file": {"filename": "", "data": b""},
        "mesh_use_embedded_materials": False,
    }


def _point_cloud(ns: int, data: FitData) -> dict[str, Any]:
    p = np.asarray(data.points_base, dtype=np.float64)
    m = p.shape[0]
    lab = data.labels
    rgb = np.array([colour(int(i)) for i in lab]).reshape(-1, 3) if m else np.zeros((0, 3))
    rgb8 = np.clip(np.round(rgb * 255), 0, 255).astype(np.uint32)
    packed = (rgb8[:, 0] << 16) | (rgb8[:, 1] << 8) | rgb8[:, 2]
    dtype = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("normal_x", "<f4"),
                      ("normal_y", "<f4"), ("normal_z", "<f4"), ("surface", "<i4"),
                      ("rgb", "<u4")])
    rec = np.zeros(m, dtype=dtype)
    for k, name in enumerate(("x", "y", "z")):
        rec[name] = p[:, k]
        rec["normal_" + name] = data.normals_base[:, k]
    rec["surface"] = lab
    rec["rgb"] = packed
    fields = [{"name": n, "offset": int(dtype.fields[n][1]), "datatype": _FLOAT32, "count": 1}
              for n in ("x", "y", "z", "normal_x", "normal_y", "normal_z")]
    fields.append({"name": "surface", "offset": int(dtype.fields["surface"][1]),
                   "datatype": _INT32, "count": 1})
    # rgb packed in a float32 field, as PCL and RViz expect
    fields.append({"name": "rgb", "offset": int(dtype.fields["rgb"][1]),
                   "datatype": _FLOAT32, "count": 1})
    return {
        "header": _header(ns, "base"),
        "height": 1,
        "width": int(m),
        "fields": fields,
        "is_bigendian": False,
        "point_step": int(dtype.itemsize),
        "row_step": int(dtype.itemsize * m),
        "data": rec.tobytes(),
        "is_dense": True,
    }


def _surface_markers(ns: int, data: FitData, report: Mapping[str, Any]) -> list[dict[str, Any]]:
    from surfid.report.mesh import surface_meshes

    markers = []
    for i, (name, mesh) in enumerate(surface_meshes(data, report)):
        rgb = colour(i)
        tri = np.asarray(mesh.vertices)[np.asarray(mesh.faces).reshape(-1)]
        markers.append(_marker(ns, _TRIANGLE_LIST, f"surface/{name}", 0, rgba=(*rgb, 0.6),
                               points=tri))
        model = data.fits[i].model
        pts = data.inlier_points(i)
        if isinstance(model, Cylinder):
            f = model.frame(pts)
            z = (pts - f[:3, 3]) @ f[:3, 2]
            pose = f.copy()
            pose[:3, 3] = f[:3, 3] + 0.5 * (z.min() + z.max()) * f[:3, 2]
            length = max(float(np.ptp(z)), 1e-3)
            d = 2.0 * model.radius
            markers.append(_marker(ns, _CYLINDER, f"primitive/{name}", 1, pose=pose,
                                   scale=(d, d, length), rgba=(*rgb, 0.25)))
        elif isinstance(model, Sphere):
            pose = np.eye(4)
            pose[:3, 3] = model.center
            d = 2.0 * model.radius
            markers.append(_marker(ns, _SPHERE, f"primitive/{name}", 1, pose=pose,
                                   scale=(d, d, d), rgba=(*rgb, 0.25)))
    ok = np.all(np.isfinite(data.tcp_base), axis=1)
    idx = np.flatnonzero(ok)
    if idx.size >= 2:
        step = max(1, idx.size // 5000)
        markers.append(_marker(ns, _LINE_STRIP, "tcp_path", 0, scale=(0.001, 0.0, 0.0),
                               rgba=(0.35, 0.35, 0.35, 0.8), points=data.tcp_base[idx[::step]]))
    return markers


def _arrow_markers(ns: int, data: FitData) -> list[dict[str, Any]]:
    m = data.points_base.shape[0]
    if m == 0:
        return []
    idx = np.unique(np.linspace(0, m - 1, min(MAX_ARROWS, m)).round().astype(int))
    lab = data.labels
    out = []
    for k, j in enumerate(idx):
        start = data.points_base[j]
        end = start + ARROW_M_PER_N * data.force_base[j]
        rgb = colour(int(lab[j]))
        out.append(_marker(ns, _ARROW, "contact_force", k, scale=(0.0015, 0.004, 0.006),
                           rgba=(*rgb, 0.9), points=[start, end]))
    return out


def run_time_offsets(data: FitData, gap: float = 1.0) -> dict[int, float]:
    """Offset [s] added to each run's times so that runs follow one another.

    The first run keeps its times; a later run that would start before the
    previous one ended plus ``gap`` is shifted to start there.
    """
    offsets: dict[int, float] = {}
    t_next = None
    for r in sorted({int(x) for x in np.unique(data.run)}):
        t = data.t[data.run == r]
        off = 0.0 if t_next is None else max(0.0, t_next - float(t[0]))
        offsets[r] = off
        t_next = float(t[-1]) + off + gap
    return offsets


MAX_STAMP_S = 2**31 - 1
"""Latest ROS time [s] a message can carry (``builtin_interfaces/msg/Time.sec``
is an int32)."""


def _ns(t: float) -> int:
    """ROS time [ns] of ``t`` [s], which :func:`write_scene` has checked."""
    return min(max(int(round(t * 1e9)), 0), MAX_STAMP_S * 10**9)


def write_scene(path: str | Path, report: Mapping[str, Any], data: FitData) -> Path:
    """Write ``scene.mcap`` (see the module docstring) and return its path.

    Parameters
    ----------
    path : path-like
    report : mapping
        ``report.json`` (surface names and object frames).
    data : FitData
        Needs ``data.robot`` for the arm's frames (without it ``/tf`` is
        left out).

    Returns
    -------
    Path

    Raises
    ------
    PipelineError
        The runs, placed one after the other, span more than ROS time can
        stamp (int32 seconds); nothing is written.
    """
    path = Path(path)
    offsets = run_time_offsets(data)
    t_glob = data.t + np.array([offsets[int(r)] for r in data.run]) if data.t.size else data.t
    t0 = float(np.nanmin(t_glob)) if t_glob.size else 0.0
    if t0 < 0.0:  # ROS time cannot be negative: start the file at the epoch
        t_glob = t_glob - t0
        t0 = 0.0
    t_end = float(np.nanmax(t_glob)) if t_glob.size else 0.0
    if not (np.isfinite(t0) and np.isfinite(t_end) and t_end <= MAX_STAMP_S):
        from surfid.errors import PipelineError

        raise PipelineError(
            f"{path}: time stamps span {t0:.6g} .. {t_end:.6g} s (runs placed one "
            f"after the other), beyond ROS time (at most {MAX_STAMP_S} s): cannot write the "
            "scene; expected time stamps within 68 years"
        )
    ns0 = _ns(t0)
    from surfid._files import atomic_writer

    with atomic_writer(path) as fh:
        writer = _SceneWriter(fh)
        robot = data.robot
        statics = []
        if robot is not None:
            statics.append(_transform(ns0, "flange", "sensor", robot.sensor.sensor2flange()))
        for s in report.get("surfaces", []):
            fr = s.get("frame")
            if fr:
                statics.append(_transform(ns0, "base", fr.get("name", s["name"]),
                                          np.asarray(fr["matrix"], dtype=np.float64)))
        writer.write("/tf_static", TF_MESSAGE, {"transforms": statics}, ns0)
        if robot is not None:
            _write_tf(writer, data, robot, t_glob)
        writer.write("/contacts", POINT_CLOUD2, _point_cloud(ns0, data), ns0)
        writer.write("/surfaces", MARKER_ARRAY,
                     {"markers": _surface_markers(ns0, data, report)}, ns0)
        writer.write("/contact_forces", MARKER_ARRAY, {"markers": _arrow_markers(ns0, data)}, ns0)
        writer.finish()
    return path


_TF_ARM = struct.Struct("<4s I iI I5s3x I7s5x 7d iI I7s1x I4s4x 7d")
"""CDR of the ``/tf`` message ``base -> flange``, ``sensor -> tcp``: its frame names
are fixed, so its layout is (alignment padding written out; checked against the
general encoder in the tests)."""


def encode_arm_tf(ns: int, flange_xyz, flange_xyzw, tcp_z: float) -> bytes:
    """:func:`encode_tf_message` of ``[base -> flange, sensor -> tcp]`` at ``ns``."""
    sec, nsec = int(ns // 1_000_000_000), int(ns % 1_000_000_000)
    return _TF_ARM.pack(b"\x00\x01\x00\x00", 2,
                        sec, nsec, 5, b"base\0", 7, b"flange\0", *flange_xyz, *flange_xyzw,
                        sec, nsec, 7, b"sensor\0", 4, b"tcp\0",
                        0.0, 0.0, tcp_z, 0.0, 0.0, 0.0, 1.0)


def _write_tf(writer: _SceneWriter, data: FitData, robot, t_glob: NDArray[np.float64]) -> None:
    from surfid.robot import forward_kinematics, tcp2sensor

    ok = np.all(np.isfinite(data.q), axis=1)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        return
    # decimate to TF_RATE_HZ
    keep, last = [], -np.inf
    period = 1.0 / TF_RATE_HZ - 1e-9
    for j, t in zip(idx.tolist(), t_glob[idx].tolist(), strict=True):
        if t - last >= period:
            keep.append(j)
            last = t
    keep = np.array(keep)
    f2b = forward_kinematics(robot, data.q[keep], "flange")
    quats = quaternion_from_matrix(f2b[:, :3, :3]).tolist()
    force = np.nan_to_num(np.maximum(data.normal_force[keep], 0.0))
    t2s = tcp2sensor(robot, force / robot.tool.spring_constant)
    pos = f2b[:, :3, 3].tolist()
    tcp_z = t2s[:, 2, 3].tolist()
    stamps = t_glob[keep].tolist()
    for k in range(len(keep)):
        ns = _ns(stamps[k])
        writer.write("/tf", TF_MESSAGE, encode_arm_tf(ns, pos[k], quats[k], tcp_z[k]), ns,
                     sequence=k)
