"""Record-level MCAP machinery of the session file (private).

Writing: CDR message layouts (template bytes plus field offsets), MCAP record
serialisation and the vectorised chunk writer (:func:`write_mcap`). Reading:
the vectorised per-chunk gather of fixed-layout messages and the per-message
``mcap_ros2`` fallback (:class:`ChunkReader`). :mod:`surfid.io.session_file`
owns the format itself (topics, metadata, time base); see
``docs/session-file.md``.
"""

from __future__ import annotations

import os
import struct
import threading
import zlib
from collections import deque
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.transforms import quaternion_from_matrix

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
class Topic:
    """One channel to write: its messages' layout, rows and per-message values.

    ``values`` maps a layout field to an (m, k) float64 array, or to a callable
    ``(start, stop) -> (stop - start, k) array`` evaluated chunk by chunk (the
    /tf poses: forward kinematics runs while earlier chunks are compressed).
    Fields not in ``values`` keep the template bytes (constant messages).
    """

    name: str
    schema: str
    layout: _Layout
    rows: NDArray[np.int64]  # rows of the union time base holding a message
    values: dict[str, Any]  # layout field -> (m, k) values or callable
    stamps: tuple[str, ...] = ("stamp",)
    durability: int = 2  # volatile
    depth: int = 100
    channel_id: int = 0


def pose7(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """[x, y, z, qx, qy, qz, qw] from transforms (n, 4, 4)."""
    out = np.empty((t.shape[0], 7))
    out[:, :3] = t[:, :3, 3]
    quaternion_from_matrix(t[:, :3, :3], out=out[:, 3:], signed_zero=True)
    return out


class _Frame:
    """Every topic's record template and the offsets of its variable fields."""

    def __init__(self, topics: list[Topic]) -> None:
        self.sizes = [_REC_HEAD + tp.layout.size for tp in topics]
        self.row = int(sum(self.sizes))
        self.templates = [
            np.frombuffer(
                struct.pack("<BQHIQQ", 5, size - 9, tp.channel_id, 0, 0, 0)
                + bytes(tp.layout.buf),
                np.uint8,
            )
            for tp, size in zip(topics, self.sizes, strict=True)
        ]
        self.stamp_offsets = [
            [_REC_HEAD + tp.layout.fields[st + "_sec"][0] for st in tp.stamps]
            for tp in topics
        ]
        self.value_offsets = [
            {name: _REC_HEAD + tp.layout.fields[name][0] for name in tp.values}
            for tp in topics
        ]


def write_mcap(
    f,
    topics: list[Topic],
    union: NDArray[np.int64],
    meta_records: list[tuple[str, dict[str, str]]],
    compression: str,
    *,
    library: str,
    schemas: Mapping[str, str],
    chunk_bytes: int,
    zstd_level: int,
    chunk_crc: bool | None = None,
) -> None:
    """Write a whole MCAP file (profile ros2) to the binary file ``f``.

    Messages are written in union-row order, within a row in ``topics`` order.
    Each chunk is built on this thread, topic by topic into a frame that fits
    in cache, while earlier chunks are compressed on worker threads and
    written in order by one more thread (numpy copies, zstd, crc32 and file
    writes release the GIL).

    Integrity: a compressed chunk carries the checksum of its records in the
    compression frame (zstd: XXH64 content checksum; lz4: content checksum),
    which every zstd / lz4 decoder verifies, and its MCAP ``uncompressed_crc``
    is 0 ("not computed", which MCAP readers skip), unless ``chunk_crc`` is
    True; an uncompressed chunk always gets the CRC-32 of its records. The
    data-end record holds the CRC-32 of the whole data section. The metadata
    records come right after the channels, before the first chunk, so that a
    file cut short still has them (:func:`salvage_mcap`).
    """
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
            struct.pack("<H", sid) + _str(name) + _str("ros2msg") + _str(schemas[name]),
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
                        depth=tp.depth, durability=tp.durability
                    )
                }
            ),
        )
        for tp in topics
    ]
    out = _Sink(f)
    out.write(MAGIC)
    out.write(_record(1, _str("ros2") + _str(library)))
    for rec in schema_recs + channel_recs:
        out.write(rec)
    # the metadata before the first chunk: a file cut short keeps it (salvage_mcap)
    meta_indexes = []
    for name, vals in meta_records:
        rec = _record(12, _str(name) + _map_str(vals))
        meta_indexes.append(
            _record(13, struct.pack("<QQ", out.pos, len(rec)) + _str(name))
        )
        out.write(rec)

    fr = _Frame(topics)
    n_topics = len(topics)
    union = np.ascontiguousarray(union, dtype="<i8")
    # header stamp (int32 sec, uint32 nanosec) of every union row as one 8-byte word
    stamp8 = (union // 10**9).astype("<u8") | ((union % 10**9).astype("<u8") << 32)
    n_rows = union.shape[0]
    step = max(16, chunk_bytes // max(fr.row, 1))
    counts = [0] * n_topics
    values = [
        {
            name: v if callable(v) else np.ascontiguousarray(v, dtype="<f8")
            for name, v in tp.values.items()
        }
        for tp in topics
    ]

    def fill(rec: NDArray[np.uint8], k: int, ka: int, kb: int, urows, heads) -> None:
        """Write the variable fields of topic k's messages ka..kb into ``rec``.

        ``rec`` is an (m, record size) byte view; ``urows`` are their union rows
        (a slice or an index array); ``heads`` caches record heads by ``ka`` for
        topics on the same rows.
        """
        m = kb - ka
        head = heads.get(ka)
        if head is None:
            head = np.empty((m, 5), "<u4")  # sequence, log time, publish time
            head[:, 0] = np.arange(ka, kb, dtype=np.uint32)
            lt = union[urows].view("<u4").reshape(m, 2)
            head[:, 1:3] = lt
            head[:, 3:5] = lt
            head = heads[ka] = head.view(np.uint8)
        rec[:, 11:31] = head
        st = stamp8[urows].view(np.uint8).reshape(m, 8)
        for off in fr.stamp_offsets[k]:
            rec[:, off : off + 8] = st
        for name, v in values[k].items():
            vals = v(ka, kb) if callable(v) else v[ka:kb]
            vals = np.ascontiguousarray(vals, dtype="<f8")
            nb = vals.shape[1] * 8 if vals.ndim == 2 else 8
            off = fr.value_offsets[k][name]
            rec[:, off : off + nb] = vals.view(np.uint8).reshape(m, nb)

    rows_cache: dict[tuple[int, ...], tuple[NDArray[np.uint8], list[int], int]] = {}

    def row_template(ks: tuple[int, ...]):
        """Template of one union row holding topics ``ks``, their offsets, its size."""
        if ks not in rows_cache:
            starts = np.concatenate([[0], np.cumsum([fr.sizes[k] for k in ks])])
            tpl = np.concatenate([fr.templates[k] for k in ks])
            rows_cache[ks] = tpl, [int(x) for x in starts[:-1]], int(starts[-1])
        return rows_cache[ks]

    # frames are reused: a chunk's frame is free again once the chunk is written,
    # and at most 2 * WORKERS + 2 chunks are in flight (see the loop below)
    n_frames = 2 * WORKERS + 3
    frames: dict[tuple[tuple[int, ...], int], NDArray[np.uint8]] = {}
    bounds = [
        np.searchsorted(tp.rows, np.arange(0, n_rows + step, step).clip(0, n_rows))
        for tp in topics
    ]

    def build(i: int, a: int, b: int):
        """Records of union rows [a, b) (chunk i) and their message index entries."""
        m = b - a
        spans = [(int(bd[i]), int(bd[i + 1])) for bd in bounds]
        index = []
        if all(kb - ka in (0, m) for ka, kb in spans):
            # each topic on every row or on none: one (m, row) frame, topics side
            # by side
            ks = tuple(k for k, (ka, kb) in enumerate(spans) if kb > ka)
            tpl, starts, row = row_template(ks)
            frame = frames.get((ks, i % n_frames))
            if frame is None or frame.shape[0] < m:
                frame = np.empty((step, row), np.uint8)
                frame[:] = tpl
                frames[(ks, i % n_frames)] = frame
            frame = frame[:m]  # the template bytes stay: only the fields change
            base = np.arange(m, dtype="<u8") * row
            heads: dict[int, NDArray[np.uint8]] = {}
            for k, s in zip(ks, starts, strict=True):
                ka, kb = spans[k]
                fill(frame[:, s : s + fr.sizes[k]], k, ka, kb, slice(a, b), heads)
                counts[k] += m
                entries = np.empty((m, 2), "<u8")
                entries[:, 0] = union[a:b]
                entries[:, 1] = base + s
                index.append((topics[k].channel_id, entries.tobytes()))
            return frame.reshape(-1), int(union[a]), int(union[b - 1]), index
        # some topics on some rows only: each topic's records on their own, then
        # scattered into place in (row, topic) order
        present = np.zeros((m, n_topics), bool)
        recs = []
        for k, (ka, kb) in enumerate(spans):
            if kb == ka:
                recs.append(None)
                continue
            rows = topics[k].rows[ka:kb]
            present[rows - a, k] = True
            rec = np.empty((kb - ka, fr.sizes[k]), np.uint8)
            rec[:] = fr.templates[k]
            fill(rec, k, ka, kb, rows, {})
            recs.append(rec)
            counts[k] += kb - ka
        lens = present * np.asarray(fr.sizes, np.int64)
        flat = np.cumsum(lens.reshape(-1)) - lens.reshape(-1)
        start = flat.reshape(m, n_topics)  # byte offset of every (row, topic)
        data = np.empty(int(lens.sum()), np.uint8)
        for k, rec in enumerate(recs):
            if rec is None:
                continue
            rows = np.flatnonzero(present[:, k])
            dest = start[rows, k]
            data[dest[:, None] + np.arange(fr.sizes[k])] = rec
            entries = np.empty((rows.size, 2), "<u8")
            entries[:, 0] = union[a + rows]
            entries[:, 1] = dest
            index.append((topics[k].channel_id, entries.tobytes()))
        return data, int(union[a]), int(union[b - 1]), index

    crc = compression == "" if chunk_crc is None else chunk_crc

    def pack(data: NDArray[np.uint8]) -> tuple[bytes | NDArray[np.uint8], int]:
        """Compressed records and the CRC of the uncompressed ones (worker thread)."""
        c = zlib.crc32(data) if crc else 0
        if compression == "zstd":
            if not hasattr(local, "zstd"):
                local.zstd = zstandard.ZstdCompressor(
                    level=zstd_level, write_checksum=True, write_content_size=True
                )
            return local.zstd.compress(data), c
        if compression == "lz4":
            return lz4.frame.compress(data, content_checksum=True), c
        return data, c

    local = threading.local()  # one compressor per worker thread
    chunk_indexes: list[bytes] = []

    def emit(data, t0: int, t1: int, index, packed, chunk_crc: int) -> None:
        chunk_start = out.pos
        body = (
            struct.pack("<QQQI", t0, t1, data.nbytes, chunk_crc)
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

    def emit_when_packed(built, fut) -> None:
        emit(*built, *fut.result())

    with (
        ThreadPoolExecutor(max_workers=WORKERS) as pool,
        ThreadPoolExecutor(max_workers=1) as writer,
    ):
        pending: deque = deque()
        for i, a in enumerate(range(0, n_rows, step)):
            built = build(i, a, min(a + step, n_rows))
            fut = pool.submit(pack, built[0])
            pending.append(writer.submit(emit_when_packed, built, fut))
            while len(pending) > 2 * WORKERS + 1:
                pending.popleft().result()
        while pending:
            pending.popleft().result()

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


def header_library(head: bytes) -> tuple[str, str] | None:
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



class ChunkReader:
    """Mixin of the session reader: gathers topics from the chunks.

    The reader provides ``f`` (the open file), ``size``, ``fail(message)`` and
    ``_pread(length, offset)``.
    """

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
        # the decoders verify the frame's content checksum where it has one
        try:
            if comp == "zstd":
                raw = zstandard.ZstdDecompressor().decompress(
                    packed, max_output_size=usize
                )
            elif comp == "lz4":
                raw = lz4.frame.decompress(packed)
            elif comp == "":
                raw = packed
            else:
                raise self.fail(
                    f"chunk at offset {start}: unsupported compression {comp!r}"
                )
        except (zstandard.ZstdError, RuntimeError) as err:  # lz4: RuntimeError
            raise self.fail(
                f"chunk at offset {start}: cannot decompress ({err}; damaged)"
            ) from err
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
            self._append_decoded(rows[topic], msg, want[topic], topic, info)
        return {topic: self._decoded_arrays(rows[topic], want[topic], topic, info)
                for topic in topics}

    @staticmethod
    def _append_decoded(r: dict[str, list], msg, kind: str, topic: str, info) -> None:
        """Append one decoded message's stamp and values to the rows ``r``."""
        r.setdefault("sec", []).append(msg.header.stamp.sec)
        r.setdefault("nsec", []).append(msg.header.stamp.nanosec)
        if kind == JOINT_STATE:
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
                [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]
            )

    def _decoded_arrays(self, r: dict[str, list], kind: str, topic: str, info):
        """The rows of :meth:`_append_decoded` as the arrays of the fast path."""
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
        arrays["_layout"] = info.get(topic, () if kind == JOINT_STATE else "")
        return arrays



# ---------------------------------------------------------------------------
# Salvaging files cut short (no summary, no footer, a chunk cut in the middle)

_FOOTER_LEN = 37  # footer record (1 + 8 + 20) and the closing magic (8)
_OPCODES = {1: "header", 2: "footer", 3: "schema", 4: "channel", 5: "message", 6: "chunk",
            7: "message index", 8: "chunk index", 9: "attachment", 10: "attachment index",
            11: "statistics", 12: "metadata", 13: "metadata index", 14: "summary offset",
            15: "data end"}


def is_complete(f, size: int) -> bool:
    """True if the MCAP file ``f`` ends with a footer record and the closing magic."""
    if size < 8 + _FOOTER_LEN:
        return False
    f.seek(size - _FOOTER_LEN)
    tail = f.read(_FOOTER_LEN)
    return tail[:9] == b"\x02\x14" + bytes(7) and tail[-8:] == MAGIC


@dataclass
class Salvage:
    """What :func:`salvage_mcap` found in a file cut short.

    Attributes
    ----------
    size : int
        File size [bytes].
    readable : int
        Byte offset where the file stops being readable: the start of the
        first record that is cut short or damaged (``size`` if the records
        end cleanly).
    stop : str
        What was found at ``readable``, for people.
    header : tuple of (str, str) or None
        ``(profile, library)``.
    schemas : dict
        id -> ``(name, encoding, data)``.
    channels : dict
        id -> ``(topic, schema id, message encoding, metadata)``.
    metadata : dict
        name -> key/value map of every complete metadata record.
    messages : int
        Complete message records recovered.
    cut_messages : int
        ... of them from the chunk cut short (not verified by a checksum).
    data_end : bool
        The data section is complete (the file is cut in its summary).
    first_time, last_time : int or None
        Smallest and largest log time of the recovered messages [ns].
    """

    size: int
    readable: int = 8
    stop: str = ""
    header: tuple[str, str] | None = None
    schemas: dict[int, tuple[str, str, bytes]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int, str, dict[str, str]]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: int = 0
    cut_messages: int = 0
    data_end: bool = False
    first_time: int | None = None
    last_time: int | None = None

    def describe(self) -> str:
        """One phrase: where the file stops being readable and what was lost."""
        lost = self.size - self.readable
        text = (f"readable up to byte {self.readable} of {self.size} ({self.stop}"
                f"{f'; {lost} bytes after it unreadable' if lost else ''})")
        if self.cut_messages:
            text += (f"; {self.cut_messages} complete messages recovered from the chunk cut "
                     "short there (not verified by a checksum)")
        return text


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


def _parse_definition(op: int, body, sal: Salvage) -> None:
    """Record a schema (op 3), channel (op 4) or metadata (op 12) record."""
    if op == 3:
        (sid,) = struct.unpack_from("<H", body, 0)
        name, o = _string(body, 2)
        enc, o = _string(body, o)
        n = _u32(body, o)
        sal.schemas[sid] = (name, enc, bytes(body[o + 4 : o + 4 + n]))
    elif op == 4:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, o = _string(body, 4)
        enc, o = _string(body, o)
        meta, _ = _string_map(body, o)
        sal.channels[cid] = (topic, sid, enc, meta)
    elif op == 12:
        name, o = _string(body, 0)
        sal.metadata[name] = _string_map(body, o)[0]


def _scan_stream(raw, sal: Salvage) -> tuple[dict[int, list[int]], int]:
    """Message record offsets per channel in a record stream, and its complete length.

    Schema and channel records met on the way (foreign writers put them in
    chunks) are recorded in ``sal``.
    """
    offsets: dict[int, list[int]] = {}
    pos, n = 0, len(raw)
    while pos + 9 <= n:
        op = raw[pos]
        (length,) = struct.unpack_from("<Q", raw, pos + 1)
        if length > n - pos - 9:
            break
        if op == 5 and length >= 22:
            (cid,) = struct.unpack_from("<H", raw, pos + 9)
            (lt,) = struct.unpack_from("<Q", raw, pos + 15)
            offsets.setdefault(cid, []).append(pos)
            sal.first_time = lt if sal.first_time is None else min(sal.first_time, lt)
            sal.last_time = lt if sal.last_time is None else max(sal.last_time, lt)
        elif op in (3, 4):
            try:
                _parse_definition(op, memoryview(raw)[pos + 9 : pos + 9 + length], sal)
            except (ValueError, struct.error, UnicodeDecodeError):
                break  # a damaged definition: the records after it are not trusted
        pos += 9 + length
    return offsets, pos


def _decompress_prefix(comp: str, packed: bytes) -> bytes:
    """As many records of a chunk cut short as its compression frame gives."""
    import lz4.frame
    import zstandard

    try:
        if comp == "zstd":
            return zstandard.ZstdDecompressor().decompressobj().decompress(packed)
        if comp == "lz4":
            return lz4.frame.LZ4FrameDecompressor().decompress(packed)
    except (zstandard.ZstdError, RuntimeError):
        return b""
    return packed if comp == "" else b""


def salvage_mcap(f, size: int, on_stream=None, *, decode: bool = True) -> Salvage:
    """Read an MCAP file front to back, up to where it stops being readable.

    What ``mcap recover`` does: records are read in file order without the
    summary; complete chunks are decompressed (and checked, as in
    :meth:`ChunkReader._load_chunk`); of a chunk cut short, the records its
    compression frame yields are kept, up to the last complete one.

    Parameters
    ----------
    f : binary file
        Open for reading; ``size`` is its length [bytes].
    on_stream : callable, optional
        ``on_stream(raw, offsets, sal)`` for every record stream holding
        messages, in file order (a decompressed chunk, or the top-level
        message records of an unchunked file): ``raw`` is the bytes of the
        complete records and ``offsets`` maps a channel id to the byte
        offsets of its message records in ``raw``.
    decode : bool
        False: only find the readable extent (chunks are not decompressed,
        the chunk cut short is not salvaged).

    Returns
    -------
    Salvage
    """
    sal = Salvage(size=size)
    f.seek(0)
    if f.read(8) != MAGIC:
        sal.readable, sal.stop = 0, "no MCAP magic"
        return sal
    pos = 8
    loose = bytearray()  # top-level message records (unchunked files)

    def flush_loose() -> None:
        if loose and decode:
            offsets, _ = _scan_stream(loose, sal)
            sal.messages += sum(len(v) for v in offsets.values())
            if on_stream is not None:
                on_stream(bytes(loose), offsets, sal)
        loose.clear()

    while True:
        if pos == size:
            sal.readable, sal.stop = pos, "the records end there, without summary or footer"
            break
        if pos + 9 > size:
            sal.readable, sal.stop = pos, "a record header cut short"
            break
        f.seek(pos)
        head = f.read(9)
        op = head[0]
        (length,) = struct.unpack_from("<Q", head, 1)
        if op == 0 or op == 2:
            sal.readable = pos
            sal.stop = "a footer" if op == 2 else "an invalid record (opcode 0)"
            break
        if length > size - pos - 9:
            sal.readable = pos
            name = _OPCODES.get(op, f"opcode {op:#04x}")
            sal.stop = f"a {name} record of {length} bytes cut short"
            if op == 6 and decode:
                flush_loose()
                _salvage_cut_chunk(f, pos, size, sal, on_stream)
            break
        if op == 6:
            flush_loose()
            if decode:
                raw = _chunk_records(f.read(length))
                if raw is None:
                    sal.readable, sal.stop = pos, "a damaged chunk"
                    break
                offsets, _ = _scan_stream(raw, sal)
                sal.messages += sum(len(v) for v in offsets.values())
                if on_stream is not None:
                    on_stream(raw, offsets, sal)
        elif op == 5:
            f.seek(pos)
            loose += f.read(9 + length)
        elif op in (1, 3, 4, 12):
            try:
                if op == 1:
                    body = f.read(length)
                    profile, o = _string(body, 0)
                    sal.header = (profile, _string(body, o)[0])
                else:
                    _parse_definition(op, f.read(length), sal)
            except (ValueError, struct.error, UnicodeDecodeError):
                sal.readable, sal.stop = pos, f"a damaged {_OPCODES[op]} record"
                break
        elif op == 15:
            sal.data_end = True
        pos += 9 + length
    flush_loose()
    return sal


def _chunk_records(body: bytes) -> bytes | None:
    """The records of a complete chunk record's body, or None if it is damaged."""
    import lz4.frame
    import zstandard

    try:
        usize, crc = struct.unpack_from("<QI", body, 16)
        comp, o = _string(body, 28)
        (clen,) = struct.unpack_from("<Q", body, o)
    except (ValueError, struct.error, UnicodeDecodeError):
        return None
    packed = body[o + 8 : o + 8 + clen]
    if len(packed) != clen or usize > 2**34 or (comp and usize > 4096 * clen + 2**20):
        return None  # inconsistent sizes (as ChunkReader._load_chunk checks)
    try:
        if comp == "zstd":
            raw = zstandard.ZstdDecompressor().decompress(packed, max_output_size=usize)
        elif comp == "lz4":
            raw = lz4.frame.decompress(packed)
        elif comp == "":
            raw = packed
        else:
            return None
    except (zstandard.ZstdError, RuntimeError):
        return None
    if len(raw) != usize or (crc and zlib.crc32(raw) != crc):
        return None
    return raw


def _salvage_cut_chunk(f, pos: int, size: int, sal: Salvage, on_stream) -> None:
    """The complete records at the start of the chunk record at ``pos``, cut by EOF."""
    f.seek(pos + 9)
    body = f.read(size - pos - 9)
    try:
        comp, o = _string(body, 28)
    except (ValueError, struct.error, UnicodeDecodeError):
        return
    raw = _decompress_prefix(comp, body[o + 8 :])
    offsets, _ = _scan_stream(raw, sal)
    count = sum(len(v) for v in offsets.values())
    sal.messages += count
    sal.cut_messages = count
    if count and on_stream is not None:
        on_stream(raw, offsets, sal)
