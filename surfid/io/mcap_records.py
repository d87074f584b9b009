"""The vectorised MCAP reader of the session file (private).

The per-chunk gather of fixed-layout messages and the per-message
``mcap_ros2`` fallback (:class:`ChunkReader`). Also re-exports the names of
:mod:`surfid.io.mcap_cdr`, :mod:`surfid.io.mcap_write` and
:mod:`surfid.io.mcap_salvage`, which were defined here before the split.
"""

from __future__ import annotations

import struct
import zlib
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numpy.typing import NDArray

from surfid.io.mcap_cdr import (
    _REC_HEAD,
    JOINT_STATE,
    MAGIC,
    WORKERS,
    _Layout,
    _learn_joint_state,
    _learn_wrench,
)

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





# The names defined here before the split (surfid.io.mcap_records.X keeps working).
from surfid.io.mcap_cdr import (  # noqa: E402
    _QOS,
    TF_MESSAGE,
    WRENCH_STAMPED,
    _Cursor,
    _joint_state_layout,
    _map_str,
    _map_u16_u64,
    _record,
    _str,
    _string,
    _string_map,
    _tf_layout,
    _u32,
    _wrench_layout,
)
from surfid.io.mcap_salvage import (  # noqa: E402
    _FOOTER_LEN,
    _OPCODES,
    Salvage,
    _chunk_records,
    _decompress_prefix,
    _parse_definition,
    _salvage_cut_chunk,
    _scan_stream,
    is_complete,
    salvage_mcap,
)
from surfid.io.mcap_write import Topic, _Frame, _Sink, pose7, write_mcap  # noqa: E402
from surfid.transforms import quaternion_from_matrix  # noqa: E402

__all__ = [
    "JOINT_STATE",
    "MAGIC",
    "TF_MESSAGE",
    "WORKERS",
    "WRENCH_STAMPED",
    "_FOOTER_LEN",
    "_OPCODES",
    "_QOS",
    "_REC_HEAD",
    "ChunkReader",
    "Salvage",
    "Topic",
    "_Cursor",
    "_Frame",
    "_Layout",
    "_Mismatch",
    "_Sink",
    "_chunk_records",
    "_decompress_prefix",
    "_joint_state_layout",
    "_learn_joint_state",
    "_learn_wrench",
    "_map_str",
    "_map_u16_u64",
    "_parse_definition",
    "_record",
    "_salvage_cut_chunk",
    "_scan_stream",
    "_str",
    "_string",
    "_string_map",
    "_tf_layout",
    "_u32",
    "_wrench_layout",
    "header_library",
    "is_complete",
    "pose7",
    "quaternion_from_matrix",
    "salvage_mcap",
    "write_mcap",
]
