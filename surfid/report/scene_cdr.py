"""CDR encoding of the scene's ROS 2 messages (tf2_msgs, sensor_msgs, visualization_msgs).

The ros2msg definitions of the message types ``scene.mcap`` holds and their
little-endian CDR encoders, written here so that the default ``surfid fit``
does not import ``mcap_ros2``; ``tests/report/test_scene_mcap.py`` checks
them byte for byte against ``mcap_ros2``'s encoder.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping
from typing import Any

import numpy as np

# --------------------------------------------------------------------------
# ROS 2 (Humble) message definitions, ros2msg text: the type, then its
# dependencies after "=" * 80 and "MSG: pkg/Type" lines

_DEFS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    "geometry_msgs/Transform": (
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"),
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"),
    "sensor_msgs/PointField": (
        "uint8 INT8    = 1\nuint8 UINT8   = 2\nuint8 INT16   = 3\nuint8 UINT16  = 4\n"
        "uint8 INT32   = 5\nuint8 UINT32  = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\n"
        "string name\nuint32 offset\nuint8  datatype\nuint32 count\n"),
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "visualization_msgs/UVCoordinate": "float32 u\nfloat32 v\n",
    "visualization_msgs/MeshFile": "string filename\nuint8[] data\n",
    "visualization_msgs/Marker": (
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n"
        "int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n"
        "int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n"
        "int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
        "builtin_interfaces/Duration lifetime\nbool frame_locked\n"
        "geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\n"
        "string texture_resource\nsensor_msgs/CompressedImage texture\n"
        "visualization_msgs/UVCoordinate[] uv_coordinates\nstring text\n"
        "string mesh_resource\nvisualization_msgs/MeshFile mesh_file\n"
        "bool mesh_use_embedded_materials\n"),
}


def _msgdef(top: str, deps: tuple[str, ...]) -> str:
    parts = [top]
    for name in deps:
        parts.append("=" * 80 + f"\nMSG: {name}\n" + _DEFS[name])
    return "\n".join(parts)


TF_MESSAGE = "tf2_msgs/msg/TFMessage"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"

SCHEMAS: dict[str, str] = {
    TF_MESSAGE: _msgdef(
        "geometry_msgs/TransformStamped[] transforms\n",
        ("geometry_msgs/TransformStamped", "std_msgs/Header", "builtin_interfaces/Time",
         "geometry_msgs/Transform", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"),
    ),
    POINT_CLOUD2: _msgdef(
        "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\n"
        "bool    is_bigendian\nuint32  point_step\nuint32  row_step\nuint8[] data\n"
        "bool is_dense\n",
        ("std_msgs/Header", "builtin_interfaces/Time", "sensor_msgs/PointField"),
    ),
    MARKER_ARRAY: _msgdef(
        "visualization_msgs/Marker[] markers\n",
        ("visualization_msgs/Marker", "std_msgs/Header", "builtin_interfaces/Time",
         "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
         "geometry_msgs/Vector3", "std_msgs/ColorRGBA", "builtin_interfaces/Duration",
         "sensor_msgs/CompressedImage", "visualization_msgs/UVCoordinate",
         "visualization_msgs/MeshFile"),
    ),
}
"""ros2msg schema text of each message type written."""



# --------------------------------------------------------------------------
# CDR (little endian, the ROS 2 wire format) of the message types above


class CdrWriter:
    """Plain CDR, little endian: what ``rmw`` and ``mcap_ros2`` write.

    Every primitive is aligned to its size counted from the end of the 4-byte
    encapsulation header; strings are a uint32 length (with the NUL), the
    UTF-8 bytes and a NUL; sequences a uint32 count and the elements.
    """

    __slots__ = ("buf",)

    _U32, _I32 = struct.Struct("<I"), struct.Struct("<i")
    _F32X2, _F32X4 = struct.Struct("<2f"), struct.Struct("<4f")
    _F64X3, _F64X4 = struct.Struct("<3d"), struct.Struct("<4d")

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")  # CDR_LE, options 0

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += bytes(pad)

    def u8(self, v: int) -> None:
        self.buf.append(int(v) & 0xFF)

    def boolean(self, v: bool) -> None:
        self.buf.append(1 if v else 0)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += self._U32.pack(int(v))

    def i32(self, v: int) -> None:
        self.align(4)
        self.buf += self._I32.pack(int(v))

    def string(self, v: str) -> None:
        data = v.encode("utf-8")
        self.u32(len(data) + 1)
        self.buf += data
        self.buf.append(0)

    def octets(self, data: bytes) -> None:
        """``uint8[]``."""
        self.u32(len(data))
        self.buf += data

    def f64s(self, fmt: struct.Struct, *v: float) -> None:
        self.align(8)
        self.buf += fmt.pack(*v)

    def f32s(self, fmt: struct.Struct, *v: float) -> None:
        self.align(4)
        self.buf += fmt.pack(*v)

    def points(self, p) -> None:
        """``geometry_msgs/Point[]`` from an (n, 3) array."""
        a = np.asarray(p, dtype="<f8").reshape(-1, 3)
        self.u32(a.shape[0])
        if a.shape[0]:
            self.align(8)
            self.buf += a.tobytes()

    def bytes(self) -> bytes:
        return bytes(self.buf)


def _cdr_time(w: CdrWriter, t: Mapping[str, int]) -> None:
    w.i32(t["sec"])
    w.u32(t["nanosec"])


def _cdr_header(w: CdrWriter, h: Mapping[str, Any]) -> None:
    _cdr_time(w, h["stamp"])
    w.string(h["frame_id"])


def _cdr_xyz(w: CdrWriter, v: Mapping[str, float]) -> None:
    w.f64s(CdrWriter._F64X3, v["x"], v["y"], v["z"])


def _cdr_quat(w: CdrWriter, q: Mapping[str, float]) -> None:
    w.f64s(CdrWriter._F64X4, q["x"], q["y"], q["z"], q["w"])


def _cdr_colour(w: CdrWriter, c: Mapping[str, float]) -> None:
    w.f32s(CdrWriter._F32X4, c["r"], c["g"], c["b"], c["a"])


def encode_tf_message(msg: Mapping[str, Any]) -> bytes:
    """CDR of a ``tf2_msgs/msg/TFMessage`` given as a dict (mcap_ros2's layout)."""
    w = CdrWriter()
    w.u32(len(msg["transforms"]))
    for t in msg["transforms"]:
        _cdr_header(w, t["header"])
        w.string(t["child_frame_id"])
        _cdr_xyz(w, t["transform"]["translation"])
        _cdr_quat(w, t["transform"]["rotation"])
    return w.bytes()


def encode_point_cloud2(msg: Mapping[str, Any]) -> bytes:
    """CDR of a ``sensor_msgs/msg/PointCloud2`` given as a dict."""
    w = CdrWriter()
    _cdr_header(w, msg["header"])
    w.u32(msg["height"])
    w.u32(msg["width"])
    w.u32(len(msg["fields"]))
    for f in msg["fields"]:
        w.string(f["name"])
        w.u32(f["offset"])
        w.u8(f["datatype"])
        w.u32(f["count"])
    w.boolean(msg["is_bigendian"])
    w.u32(msg["point_step"])
    w.u32(msg["row_step"])
    w.octets(msg["data"])
    w.boolean(msg["is_dense"])
    return w.bytes()


def _cdr_marker(w: CdrWriter, m: Mapping[str, Any]) -> None:
    _cdr_header(w, m["header"])
    w.string(m["ns"])
    w.i32(m["id"])
    w.i32(m["type"])
    w.i32(m["action"])
    _cdr_xyz(w, m["pose"]["position"])
    _cdr_quat(w, m["pose"]["orientation"])
    _cdr_xyz(w, m["scale"])
    _cdr_colour(w, m["color"])
    w.i32(m["lifetime"]["sec"])
    w.u32(m["lifetime"]["nanosec"])
    w.boolean(m["frame_locked"])
    pts = m["points"]
    w.points(pts if isinstance(pts, np.ndarray) else [[p["x"], p["y"], p["z"]] for p in pts])
    w.u32(len(m["colors"]))
    for c in m["colors"]:
        _cdr_colour(w, c)
    w.string(m["texture_resource"])
    _cdr_header(w, m["texture"]["header"])
    w.string(m["texture"]["format"])
    w.octets(m["texture"]["data"])
    w.u32(len(m["uv_coordinates"]))
    for uv in m["uv_coordinates"]:
        w.f32s(CdrWriter._F32X2, uv["u"], uv["v"])
    w.string(m["text"])
    w.string(m["mesh_resource"])
    w.string(m["mesh_file"]["filename"])
    w.octets(m["mesh_file"]["data"])
    w.boolean(m["mesh_use_embedded_materials"])


def encode_marker_array(msg: Mapping[str, Any]) -> bytes:
    """CDR of a ``visualization_msgs/msg/MarkerArray`` given as a dict."""
    w = CdrWriter()
    w.u32(len(msg["markers"]))
    for m in msg["markers"]:
        _cdr_marker(w, m)
    return w.bytes()


ENCODERS = {TF_MESSAGE: encode_tf_message, POINT_CLOUD2: encode_point_cloud2,
            MARKER_ARRAY: encode_marker_array}
"""CDR encoder of each message type written (dicts as ``mcap_ros2`` takes them;
marker points may also be an (n, 3) array)."""
