"""MCAP records and CDR message layouts of the session file (private).

CDR layouts (template bytes plus the offsets of the variable fields), the
serialisation of MCAP records and the parsing of their strings and maps.
The chunk writer is :mod:`surfid.io.mcap_write`, the vectorised reader
:mod:`surfid.io.mcap_records`, the recovery of files cut short
:mod:`surfid.io.mcap_salvage`; :mod:`surfid.io.session_file` owns the format
itself (topics, metadata, time base); see ``docs/session-file.md``.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

MAGIC = b"\x89MCAP0\r\n"
JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
WORKERS = max(1, min(4, os.cpu_count() or 1))  #: compression / decompression threads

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



def _u32(b, o: int) -> int:
    return struct.unpack_from("<I", b, o)[0]


def _string(b, o: int) -> tuple[str, int]:
    n = _u32(b, o)
    if o + 4 + n > len(b):
        raise ValueError("string beyond the record")
    return bytes(b[o + 4 : o + 4 + n]).decode(), o + 4 + n


def _string_map(b, o: int) -> tuple[dict[str, str], int]:
    n = _u32(b, o)
    end = o + 4 + n
    if end > len(b):
        raise ValueError("map beyond the record")
    o += 4
    out = {}
    while o < end:
        k, o = _string(b, o)
        v, o = _string(b, o)
        out[k] = v
    return out, end


