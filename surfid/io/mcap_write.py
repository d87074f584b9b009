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


def crc32_combine(crc1: int, crc2: int, len2: int) -> int:
    """CRC-32 of ``a + b`` from ``crc1 = crc32(a)``, ``crc2 = crc32(b)``, ``len2 = len(b)``.

    The CRC is linear over GF(2): appending ``len2`` zero bytes to ``a`` is a
    32 x 32 bit matrix applied to ``crc1``, built by repeated squaring of
    the one-zero-bit operator (``log2(len2)`` steps), then ``crc2`` is added.
    Lets the streaming writer checksum chunks as they are made, before the
    bytes that precede them are known.

    Examples
    --------
    >>> a, b = b"surfid ", b"session"
    >>> crc32_combine(zlib.crc32(a), zlib.crc32(b), len(b)) == zlib.crc32(a + b)
    True
    """
    if len2 <= 0:
        return crc1

    def times(mat: list[int], vec: int) -> int:
        acc, i = 0, 0
        while vec:
            if vec & 1:
                acc ^= mat[i]
            vec >>= 1
            i += 1
        return acc

    def square(mat: list[int]) -> list[int]:
        return [times(mat, mat[n]) for n in range(32)]

    odd = [0xEDB88320] + [1 << n for n in range(31)]  # one zero bit
    even = square(odd)  # two zero bits
    odd = square(even)  # four zero bits
    while True:
        even = square(odd)  # one zero byte on the first pass, then doubling
        if len2 & 1:
            crc1 = times(even, crc1)
        len2 >>= 1
        if not len2:
            break
        odd = square(even)
        if len2 & 1:
            crc1 = times(odd, crc1)
        len2 >>= 1
        if not len2:
            break
    return crc1 ^ crc2


@dataclass
class ChunkBlob:
    """One chunk record and its message index records, independent of its position.

    ``parts`` are the bytes in file order; the chunk index entry (absolute
    offsets) is made when the blob is written (:meth:`ChunkBuilder.emit`).
    """

    parts: list[Any]
    t0: int
    t1: int
    chunk_len: int
    index_offsets: dict[int, int]  # channel id -> offset from the chunk's start
    packed_len: int
    usize: int
    nbytes: int


class ChunkBuilder:
    """Everything of an MCAP file (profile ros2) but the order of the calls.

    Record templates and offsets (:class:`_Frame`), the schema and channel
    records, the building of a chunk's records from the values
    (:meth:`build`), their compression (:meth:`pack`, on worker threads), the
    chunk and message index records (:meth:`blob`, position independent),
    and the file's prologue and summary. :func:`write_mcap` and the
    streaming session writer call the same methods in the same order per
    chunk, so they give the same bytes.
    """

    def __init__(
        self,
        topics: list[Topic],
        compression: str,
        *,
        library: str,
        schemas: Mapping[str, str],
        chunk_bytes: int,
        zstd_level: int,
        chunk_crc: bool | None = None,
    ) -> None:
        schema_ids: dict[str, int] = {}
        for tp in topics:
            schema_ids.setdefault(tp.schema, len(schema_ids) + 1)
        for cid, tp in enumerate(topics, start=1):
            tp.channel_id = cid
        self.topics = topics
        self.schema_ids = schema_ids
        self.library = library
        self.compression = compression
        self.zstd_level = zstd_level
        self.schema_recs = [
            _record(
                3,
                struct.pack("<H", sid) + _str(name) + _str("ros2msg") + _str(schemas[name]),
            )
            for name, sid in schema_ids.items()
        ]
        self.channel_recs = [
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
        self.fr = _Frame(topics)
        self.step = max(16, chunk_bytes // max(self.fr.row, 1))
        self.counts = [0] * len(topics)
        self.rows_cache: dict[tuple[int, ...], tuple[NDArray[np.uint8], list[int], int]] = {}
        # frames are reused: a chunk's frame is free again once the chunk is
        # written, and at most 2 * WORKERS + 2 chunks are in flight
        self.n_frames = 2 * WORKERS + 3
        self.frames: dict[tuple[tuple[int, ...], int], NDArray[np.uint8]] = {}
        self.crc = compression == "" if chunk_crc is None else chunk_crc
        self.local = threading.local()  # one compressor per worker thread
        self.chunk_indexes: list[bytes] = []
        self.meta_indexes: list[bytes] = []
        self.n_meta = 0

    # -- the records before the first chunk -----------------------------------------

    def prologue(self, meta_records: list[tuple[str, dict[str, str]]]) -> bytes:
        """Magic, header, schemas, channels and the metadata (file offset 0 on)."""
        parts = [MAGIC, _record(1, _str("ros2") + _str(self.library))]
        parts += self.schema_recs + self.channel_recs
        pos = sum(len(p) for p in parts)
        # the metadata before the first chunk: a file cut short keeps it (salvage_mcap)
        self.meta_indexes = []
        for name, vals in meta_records:
            rec = _record(12, _str(name) + _map_str(vals))
            self.meta_indexes.append(_record(13, struct.pack("<QQ", pos, len(rec)) + _str(name)))
            parts.append(rec)
            pos += len(rec)
        self.n_meta = len(meta_records)
        return b"".join(parts)

    # -- one chunk -------------------------------------------------------------------

    def _fill(self, rec, k: int, ka: int, kb: int, urows, heads, union, stamp8, values) -> None:
        """Write the variable fields of topic k's messages ka..kb into ``rec``.

        ``rec`` is an (m, record size) byte view; ``urows`` are their union rows
        (a slice or an index array); ``heads`` caches record heads by ``ka`` for
        topics on the same rows.
        """
        fr = self.fr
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

    def _row_template(self, ks: tuple[int, ...]):
        """Template of one union row holding topics ``ks``, their offsets, its size."""
        if ks not in self.rows_cache:
            fr = self.fr
            starts = np.concatenate([[0], np.cumsum([fr.sizes[k] for k in ks])])
            tpl = np.concatenate([fr.templates[k] for k in ks])
            self.rows_cache[ks] = tpl, [int(x) for x in starts[:-1]], int(starts[-1])
        return self.rows_cache[ks]

    def build(self, i: int, a: int, b: int, spans, union, stamp8, values):
        """Records of union rows [a, b) (chunk i) and their message index entries.

        ``spans[k] = (ka, kb)``: topic k's messages in the chunk; ``union`` and
        ``stamp8`` cover at least rows [0, b); ``values[k]`` maps a field to an
        array or a callable covering topic k's messages (see :class:`Topic`).
        """
        fr, topics = self.fr, self.topics
        n_topics = len(topics)
        step = self.step
        m = b - a
        index = []
        if all(kb - ka in (0, m) for ka, kb in spans):
            # each topic on every row or on none: one (m, row) frame, topics side
            # by side
            ks = tuple(k for k, (ka, kb) in enumerate(spans) if kb > ka)
            tpl, starts, row = self._row_template(ks)
            frame = self.frames.get((ks, i % self.n_frames))
            if frame is None or frame.shape[0] < m:
                frame = np.empty((step, row), np.uint8)
                frame[:] = tpl
                self.frames[(ks, i % self.n_frames)] = frame
            frame = frame[:m]  # the template bytes stay: only the fields change
            base = np.arange(m, dtype="<u8") * row
            heads: dict[int, NDArray[np.uint8]] = {}
            for k, s in zip(ks, starts, strict=True):
                ka, kb = spans[k]
                self._fill(frame[:, s : s + fr.sizes[k]], k, ka, kb, slice(a, b), heads,
                           union, stamp8, values)
                self.counts[k] += m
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
            self._fill(rec, k, ka, kb, rows, {}, union, stamp8, values)
            recs.append(rec)
            self.counts[k] += kb - ka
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

    def pack(self, data: NDArray[np.uint8]) -> tuple[bytes | NDArray[np.uint8], int]:
        """Compressed records and the CRC of the uncompressed ones (worker thread)."""
        c = zlib.crc32(data) if self.crc else 0
        if self.compression == "zstd":
            import zstandard

            if not hasattr(self.local, "zstd"):
                self.local.zstd = zstandard.ZstdCompressor(
                    level=self.zstd_level, write_checksum=True, write_content_size=True
                )
            return self.local.zstd.compress(data), c
        if self.compression == "lz4":
            import lz4.frame

            return lz4.frame.compress(data, content_checksum=True), c
        return data, c

    def blob(self, data, t0: int, t1: int, index, packed, chunk_crc: int) -> ChunkBlob:
        """The chunk record and its message index records (position independent)."""
        body = (
            struct.pack("<QQQI", t0, t1, data.nbytes, chunk_crc)
            + _str(self.compression)
            + struct.pack("<Q", len(packed))
        )
        parts = [struct.pack("<BQ", 6, len(body) + len(packed)) + body, packed]
        chunk_len = len(parts[0]) + len(packed)
        pos = chunk_len
        offsets: dict[int, int] = {}
        for cid, eb in index:
            offsets[cid] = pos
            rec = _record(7, struct.pack("<HI", cid, len(eb)) + eb)
            parts.append(rec)
            pos += len(rec)
        return ChunkBlob(parts, t0, t1, chunk_len, offsets, len(packed), int(data.nbytes), pos)

    def emit(self, out: _Sink, blob: ChunkBlob, *, checksum: bool = True) -> None:
        """Write ``blob`` at the current position and make its chunk index entry.

        ``checksum=False``: the data CRC is not updated (the caller combines
        the CRC it computed ahead, :func:`crc32_combine`).
        """
        chunk_start = out.pos
        for part in blob.parts:
            if checksum:
                out.write(part)
            else:
                out.f.write(part)
                out.pos += len(part)
        self.chunk_indexes.append(
            _record(
                8,
                struct.pack("<QQQQ", blob.t0, blob.t1, chunk_start, blob.chunk_len)
                + _map_u16_u64({cid: chunk_start + o for cid, o in blob.index_offsets.items()})
                + struct.pack("<Q", blob.nbytes - blob.chunk_len)
                + _str(self.compression)
                + struct.pack("<QQ", blob.packed_len, blob.usize),
            )
        )

    # -- the records after the last chunk -------------------------------------------

    def epilogue(self, out: _Sink, f, t_first: int, t_last: int) -> None:
        """Data end, summary (statistics and indexes), footer and closing magic."""
        out.write(_record(15, struct.pack("<I", out.crc)))
        topics = self.topics
        total = sum(self.counts)
        stats = _record(
            11,
            struct.pack(
                "<QHIIIIQQ",
                total,
                len(self.schema_ids),
                len(topics),
                0,
                self.n_meta,
                len(self.chunk_indexes),
                t_first if total else 0,
                t_last if total else 0,
            )
            + _map_u16_u64(
                {tp.channel_id: c for tp, c in zip(topics, self.counts, strict=True)}
            ),
        )
        summary_start = out.pos
        out.crc = 0
        groups = [
            (3, self.schema_recs),
            (4, self.channel_recs),
            (11, [stats]),
            (13, self.meta_indexes),
            (8, self.chunk_indexes),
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


def stamp_words(union: NDArray[np.int64]) -> NDArray[np.uint64]:
    """The header stamp (int32 sec, uint32 nanosec) of every row as one 8-byte word."""
    return (union // 10**9).astype("<u8") | ((union % 10**9).astype("<u8") << 32)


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
    cb = ChunkBuilder(topics, compression, library=library, schemas=schemas,
                      chunk_bytes=chunk_bytes, zstd_level=zstd_level, chunk_crc=chunk_crc)
    out = _Sink(f)
    out.write(cb.prologue(meta_records))
    union = np.ascontiguousarray(union, dtype="<i8")
    stamp8 = stamp_words(union)
    n_rows = union.shape[0]
    step = cb.step
    values = [
        {
            name: v if callable(v) else np.ascontiguousarray(v, dtype="<f8")
            for name, v in tp.values.items()
        }
        for tp in topics
    ]
    bounds = [
        np.searchsorted(tp.rows, np.arange(0, n_rows + step, step).clip(0, n_rows))
        for tp in topics
    ]

    def emit_when_packed(built, fut) -> None:
        cb.emit(out, cb.blob(*built, *fut.result()))

    with (
        ThreadPoolExecutor(max_workers=WORKERS) as pool,
        ThreadPoolExecutor(max_workers=1) as writer,
    ):
        pending: deque = deque()
        for i, a in enumerate(range(0, n_rows, step)):
            b = min(a + step, n_rows)
            spans = [(int(bd[i]), int(bd[i + 1])) for bd in bounds]
            built = cb.build(i, a, b, spans, union, stamp8, values)
            fut = pool.submit(cb.pack, built[0])
            pending.append(writer.submit(emit_when_packed, built, fut))
            while len(pending) > 2 * WORKERS + 1:
                pending.popleft().result()
        while pending:
            pending.popleft().result()
    cb.epilogue(out, f, int(union[0]) if n_rows else 0, int(union[-1]) if n_rows else 0)
