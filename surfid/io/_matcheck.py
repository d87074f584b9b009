"""Structural check of a MAT-file level 5 before :func:`scipy.io.loadmat` reads it.

scipy's compiled reader (``_mio5_utils``) trusts the type codes and sizes of
the data elements: a corrupted type code makes it dereference a null pointer
and the whole process dies with a segmentation fault, which no ``except``
can catch. :func:`check_mat5` walks the element tree (MathWorks, *MAT-File
Format*, level 5: every element is a tag — type and byte count, or the
4-byte "small data element" form — followed by its data padded to 8 bytes;
an ``miMATRIX`` holds a sequence of such elements; an ``miCOMPRESSED`` one,
unpadded, holds a zlib stream of one element) and raises a one-line
:class:`~surfid.errors.LogFormatError` on the first element that is not
well formed, so that scipy only ever sees well-formed files.
"""

from __future__ import annotations

import struct
import zlib

from surfid.errors import LogFormatError

__all__ = ["check_mat5"]

_NUMERIC = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8}
"""Fixed-size data types (miINT8 ... miUINT64) and their item sizes [bytes]."""
_TEXT = {16, 17, 18}  # miUTF8, miUTF16, miUTF32
_MATRIX, _COMPRESSED = 14, 15
_VALID = set(_NUMERIC) | _TEXT | {_MATRIX, _COMPRESSED}
_MAX_DEPTH = 32
_MAX_INFLATE = 1 << 30  # bytes one compressed element may inflate to


def check_mat5(data: bytes, path: str) -> None:
    """Refuse a level-5 MAT-file whose element tree is not well formed.

    Parameters
    ----------
    data : bytes
        The whole file.
    path : str
        For the messages.

    Raises
    ------
    LogFormatError
        Naming the byte offset of the first bad element and what is wrong.
    """
    if len(data) < 128:
        raise LogFormatError("not a readable MAT-file version 5 (header cut short: "
                             f"{len(data)} of 128 bytes)", path=path)
    if data[124:126] == b"\x00\x02":  # version 0x0200 big-endian: v7.3 (HDF5)
        return  # left to loadmat, which says what it is
    endian = {b"IM": "<", b"MI": ">"}.get(data[126:128])
    if endian is None:
        raise LogFormatError("not a readable MAT-file version 5 (bad endian indicator "
                             "at byte 126)", path=path)
    _walk(data, 128, len(data), endian, path, 0, 0, top=True)


def _bad(path: str, where: int, what: str) -> LogFormatError:
    return LogFormatError(f"not a readable MAT-file version 5 (damaged: {what} at byte "
                          f"{where})", path=path)


def _tag(buf: bytes, off: int, end: int, e: str, path: str, base: int):
    if end - off < 8:
        if end - off >= 4:
            first = struct.unpack_from(e + "I", buf, off)[0]
            if first >> 16:  # small element that ends the buffer
                return first & 0xFFFF, first >> 16, off + 4, 4
        raise _bad(path, base + off, f"element tag cut short ({end - off} bytes left)")
    first = struct.unpack_from(e + "I", buf, off)[0]
    if first >> 16:  # small data element: size in the upper half, data in 4 bytes
        typ, size = first & 0xFFFF, first >> 16
        if size > 4:
            raise _bad(path, base + off, f"small element of {size} bytes (at most 4)")
        return typ, size, off + 4, 8
    typ, size = first, struct.unpack_from(e + "I", buf, off + 4)[0]
    return typ, size, off + 8, 8 + size + (-size) % 8


def _walk(buf: bytes, off: int, end: int, e: str, path: str, base: int, depth: int,
          *, top: bool = False) -> None:
    if depth > _MAX_DEPTH:
        raise _bad(path, base + off, f"elements nested more than {_MAX_DEPTH} deep")
    while off < end:
        if top and end - off < 8 and not any(buf[off:end]):
            return  # trailing padding
        typ, size, start, step = _tag(buf, off, end, e, path, base)
        if typ not in _VALID:
            raise _bad(path, base + off, f"unknown element type {typ}")
        if start + size > end:
            raise _bad(path, base + off, f"element of {size} bytes runs past its container "
                       f"({end - start} bytes left)")
        if typ in _NUMERIC and size % _NUMERIC[typ]:
            raise _bad(path, base + off, f"{size} bytes are not whole items of type {typ}")
        if typ == _COMPRESSED:
            if not top:
                raise _bad(path, base + off, "compressed element inside a matrix")
            inner = _inflate(buf[start:start + size], path, base + off)
            _walk(inner, 0, len(inner), e, path, base + start, depth + 1)
            step = 8 + size  # compressed elements are not padded
        elif typ == _MATRIX:
            _matrix(buf, start, start + size, e, path, base, depth + 1)
        elif top:
            raise _bad(path, base + off, f"element of type {typ} outside a matrix")
        off = min(off + step, end) if not top else off + step


def _inflate(blob: bytes, path: str, where: int) -> bytes:
    d = zlib.decompressobj()
    try:
        out = d.decompress(blob, _MAX_INFLATE)
    except zlib.error as err:
        raise _bad(path, where, f"compressed element does not inflate ({err})") from None
    if d.unconsumed_tail:
        raise _bad(path, where, f"compressed element inflates beyond {_MAX_INFLATE} bytes")
    return out


def _elements(buf: bytes, off: int, end: int, e: str, path: str, base: int
              ) -> list[tuple[int, int, int, int]]:
    """The elements (type, size, data offset, tag offset) between off and end."""
    out = []
    while off < end:
        typ, size, start, step = _tag(buf, off, end, e, path, base)
        if typ not in _VALID:
            raise _bad(path, base + off, f"unknown element type {typ}")
        if start + size > end:
            raise _bad(path, base + off, f"element of {size} bytes runs past its container "
                       f"({end - start} bytes left)")
        if typ in _NUMERIC and size % _NUMERIC[typ]:
            raise _bad(path, base + off, f"{size} bytes are not whole items of type {typ}")
        out.append((typ, size, start, off))
        off = min(off + step, end)
    return out


_NUMERIC_CLASSES = set(range(6, 16))  # double, single, int8 ... uint64
_CELL, _STRUCT, _OBJECT, _CHAR, _SPARSE = 1, 2, 3, 4, 5


def _matrix(buf: bytes, off: int, end: int, e: str, path: str, base: int,
            depth: int) -> None:
    """An miMATRIX: flags, dimensions, name, then the elements its class needs."""
    if depth > _MAX_DEPTH:
        raise _bad(path, base + off, f"elements nested more than {_MAX_DEPTH} deep")
    if off == end:
        return  # an empty matrix (e.g. an empty cell)
    els = _elements(buf, off, end, e, path, base)
    if len(els) < 3:
        raise _bad(path, base + off, "matrix without its flags, dimensions and name")
    (ft, fs, fo, _), (dt, ds, do, dtag), (nt, _, _, ntag) = els[:3]
    if ft != 6 or fs != 8:
        raise _bad(path, base + off, "matrix without its array-flags element")
    word = struct.unpack_from(e + "I", buf, fo)[0]
    cls, complex_ = word & 0xFF, bool(word & 0x800)
    if not 1 <= cls <= 15:
        raise _bad(path, base + off, f"unknown array class {cls}")
    if dt != 5 or ds < 8:
        raise _bad(path, base + dtag, "matrix without a valid dimensions element")
    dims = struct.unpack_from(f"{e}{ds // 4}i", buf, do)
    if min(dims) < 0:
        raise _bad(path, base + dtag, f"negative dimension in {dims}")
    rest = els[3:]
    if cls == _OBJECT:  # its class name comes before the fields
        if nt != 1 or not rest or rest[0][0] != 1:
            raise _bad(path, base + ntag, "object without its class name")
        rest = rest[1:]
    elif nt != 1:
        raise _bad(path, base + ntag, f"matrix name of type {nt} (expected miINT8)")
    parts = 1 + complex_
    if cls in _NUMERIC_CLASSES or cls == _CHAR:
        want = {t for t in _NUMERIC} | (_TEXT if cls == _CHAR else set())
        if len(rest) != parts or any(t not in want for t, *_ in rest):
            raise _bad(path, base + off, f"class-{cls} matrix needs {parts} numeric data "
                       f"element(s), found types {[t for t, *_ in rest]}")
    elif cls == _SPARSE:
        if len(rest) != 2 + parts or any(t not in _NUMERIC for t, *_ in rest):
            raise _bad(path, base + off, "sparse matrix without its ir, jc and data elements")
    elif cls == _CELL:
        if any(t != _MATRIX for t, *_ in rest):
            raise _bad(path, base + off, "cell array holding an element that is no matrix")
    else:  # struct or object: field-name length, field names, then one matrix per field
        if len(rest) < 2 or rest[0][0] != 5 or rest[0][1] != 4 or rest[1][0] != 1:
            raise _bad(path, base + off, "struct without its field names")
        if any(t != _MATRIX for t, *_ in rest[2:]):
            raise _bad(path, base + off, "struct field that is no matrix")
    for t, size, start, _ in rest:
        if t == _MATRIX:
            _matrix(buf, start, start + size, e, path, base, depth + 1)
