"""Recovery of MCAP files cut short: no summary, no footer, a chunk cut (private).

See ``docs/session-file.md``, "Files cut short".
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field

from surfid.io.mcap_cdr import MAGIC, _string, _string_map, _u32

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

