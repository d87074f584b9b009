"""The vectorised MCAP chunk writer of the session file (private).

:func:`write_mcap` writes a whole file; the pieces (:class:`ChunkBuilder`:
record templates, chunk building, compression, chunk and summary records)
are shared with the streaming writer :mod:`surfid.io.session_stream`, so both
give the same bytes for the same messages. See ``docs/session-file.md``.
"""

from __future__ import annotations

import struct
import threading
import zlib
from collections import deque
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from surfid.io.mcap_cdr import (
    _QOS,
    _REC_HEAD,
    MAGIC,
    WORKERS,
    _Layout,
    _map_str,
    _map_u16_u64,
    _record,
    _str,
)
from surfid.transforms import quaternion_from_matrix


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


