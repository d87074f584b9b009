"""Test helpers for the peers' suites: a PCD reader and normal estimation.

Written here from the format and method descriptions (no code taken from the
peers):

- :func:`read_pcd` reads Point Cloud Library ``.pcd`` files (header
  ``VERSION``/``FIELDS``/``SIZE``/``TYPE``/``COUNT``/``WIDTH``/``HEIGHT``/
  ``VIEWPOINT``/``POINTS``/``DATA``; data ``ascii``, ``binary`` (packed
  records, little-endian) or ``binary_compressed`` (LZF-compressed,
  field-major), as documented at pointclouds.org "The PCD file format").
- :func:`estimate_normals` gives each point the normal a user without
  measured normals would use: the direction of least variance of its k
  nearest neighbours (PCA), oriented consistently (towards a viewpoint, or
  away from a given centre).
- :func:`cylinder_ls_points_only` is an independent points-only least-squares
  cylinder (scipy ``least_squares`` on orthogonal distances), the reference
  the points-and-normals fits are compared with.

Everything is SI (metres); PCL files are in metres as well.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

_NUMPY_TYPES = {
    ("F", 4): "<f4",
    ("F", 8): "<f8",
    ("I", 1): "i1",
    ("I", 2): "<i2",
    ("I", 4): "<i4",
    ("I", 8): "<i8",
    ("U", 1): "u1",
    ("U", 2): "<u2",
    ("U", 4): "<u4",
    ("U", 8): "<u8",
}


def lzf_decompress(data: bytes, size: int) -> bytes:
    """Decompress an LZF stream (liblzf format) to ``size`` bytes.

    A control byte below 32 starts a literal run of ``ctrl + 1`` bytes; any
    other is a back reference: length ``ctrl >> 5`` (7 means "add the next
    byte"), plus 2, copied from ``(ctrl & 31) << 8 | next`` + 1 bytes back.
    """
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        ctrl = data[i]
        i += 1
        if ctrl < 32:
            out += data[i : i + ctrl + 1]
            i += ctrl + 1
            continue
        length = ctrl >> 5
        if length == 7:
            length += data[i]
            i += 1
        ref = len(out) - ((ctrl & 0x1F) << 8) - data[i] - 1
        i += 1
        length += 2
        if ref < 0:
            raise ValueError("LZF: back reference before the start of the data")
        if ref + length <= len(out):
            out += out[ref : ref + length]
        else:  # overlapping copy: byte by byte
            for k in range(length):
                out.append(out[ref + k])
    if len(out) != size:
        raise ValueError(f"LZF: expected {size} bytes, got {len(out)}")
    return bytes(out)


def read_pcd(path: str | Path) -> dict[str, np.ndarray]:
    """Read a PCD file into a dict of field name -> array.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    fields : dict of str to ndarray
        One entry per field, shape (n,) (or (n, count) for ``COUNT`` > 1), in
        the file's order (organized clouds: row-major, ``HEIGHT`` rows of
        ``WIDTH``); plus ``"_width"`` and ``"_height"`` (0-d int arrays).

    Raises
    ------
    ValueError
        Malformed header or data, naming the file and the line.
    """
    path = Path(path)
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    line_no = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise ValueError(f"{path}: no DATA line in the header")
        line_no += 1
        line = raw[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    for key in ("FIELDS", "SIZE", "TYPE", "POINTS", "DATA"):
        if key not in header:
            raise ValueError(
                f"{path}: header has no {key} line (before line {line_no})"
            )
    names = header["FIELDS"]
    sizes = [int(s) for s in header["SIZE"]]
    types = header["TYPE"]
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(names))]
    if not len(names) == len(sizes) == len(types) == len(counts):
        raise ValueError(f"{path}: FIELDS, SIZE, TYPE and COUNT differ in length")
    n = int(header["POINTS"][0])
    width = int(header.get("WIDTH", [str(n)])[0])
    height = int(header.get("HEIGHT", ["1"])[0])
    dtypes = []
    for name, size, typ, cnt in zip(names, sizes, types, counts, strict=True):
        if (typ, size) not in _NUMPY_TYPES:
            raise ValueError(
                f"{path}: field {name}: unsupported TYPE {typ} SIZE {size}"
            )
        dtypes.append((name, _NUMPY_TYPES[(typ, size)], cnt))
    mode = header["DATA"][0].lower()
    out: dict[str, np.ndarray] = {}
    if mode == "ascii":
        text = raw[pos:].decode("ascii").split("\n")
        rows = [r for r in text if r.strip()]
        ncol = sum(counts)
        if len(rows) != n:
            raise ValueError(f"{path}: POINTS {n} but {len(rows)} data lines")
        table = np.empty((n, ncol), dtype=np.float64)
        for k, row in enumerate(rows):
            vals = row.split()
            if len(vals) != ncol:
                raise ValueError(
                    f"{path}:{line_no + 1 + k}: expected {ncol} values, got {len(vals)}"
                )
            table[k] = [float(v) for v in vals]
        col = 0
        for name, dt, cnt in dtypes:
            block = table[:, col : col + cnt].astype(dt)
            out[name] = block[:, 0] if cnt == 1 else block
            col += cnt
    elif mode == "binary":
        rec = np.dtype(
            [(nm, dt, (cnt,)) if cnt > 1 else (nm, dt) for nm, dt, cnt in dtypes]
        )
        need = n * rec.itemsize
        if len(raw) - pos < need:
            raise ValueError(
                f"{path}: binary data holds {len(raw) - pos} bytes, need {need}"
            )
        arr = np.frombuffer(raw, dtype=rec, count=n, offset=pos)
        for nm, _, _ in dtypes:
            out[nm] = np.array(arr[nm])
    elif mode == "binary_compressed":
        csize, usize = struct.unpack_from("<II", raw, pos)
        data = lzf_decompress(raw[pos + 8 : pos + 8 + csize], usize)
        off = 0
        for nm, dt, cnt in dtypes:  # field-major: all points of one field
            d = np.dtype(dt)
            block = np.frombuffer(data, dtype=d, count=n * cnt, offset=off)
            out[nm] = np.array(block if cnt == 1 else block.reshape(n, cnt))
            off += n * cnt * d.itemsize
    else:
        raise ValueError(f"{path}:{line_no}: unknown DATA mode {mode!r}")
    out["_width"] = np.array(width)
    out["_height"] = np.array(height)
    return out


def write_pcd_binary(
    path: str | Path, columns: dict[str, np.ndarray], comment: str
) -> None:
    """Write float columns (each (n,)) as a binary float32 PCD file, atomically
    (used by the scripts in ``data/``)."""
    path = Path(path)
    names = list(columns)
    n = len(columns[names[0]])
    rec = np.empty(n, dtype=[(k, "<f4") for k in names])
    for k in names:
        rec[k] = columns[k]
    header = "\n".join([
        f"# .PCD v0.7 - Point Cloud Data file format - {comment}",
        "VERSION 0.7",
        "FIELDS " + " ".join(names),
        "SIZE " + " ".join("4" for _ in names),
        "TYPE " + " ".join("F" for _ in names),
        "COUNT " + " ".join("1" for _ in names),
        f"WIDTH {n}",
        "HEIGHT 1",
        "VIEWPOINT 0 0 0 1 0 0 0",
        f"POINTS {n}",
        "DATA binary",
    ]) + "\n"
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(header.encode("ascii") + rec.tobytes())
    tmp.replace(path)


def estimate_normals(
    points: np.ndarray,
    k: int = 12,
    *,
    viewpoint: np.ndarray | None = None,
    away_from: np.ndarray | None = None,
) -> np.ndarray:
    """PCA normals of the k nearest neighbours, oriented consistently.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Positions [m].
    k : int
        Neighbourhood size (the point itself included).
    viewpoint : ndarray, shape (3,), optional
        Flip each normal to face this point (a scanner's position: the
        visible side of a surface faces the sensor; PCL's convention).
    away_from : ndarray, shape (3,), optional
        Flip each normal to point away from this point (the outside of a
        closed solid seen from a point inside it).

    Returns
    -------
    normals : ndarray, shape (n, 3)
        Unit normals (eigenvector of the smallest eigenvalue of the
        neighbourhood covariance).
    """
    from scipy.spatial import cKDTree

    x = np.asarray(points, dtype=np.float64)
    _, idx = cKDTree(x).query(x, k=min(k, x.shape[0]))
    nb = x[idx]  # (n, k, 3)
    d = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", d, d)
    _, vecs = np.linalg.eigh(cov)
    nrm = vecs[:, :, 0]
    if viewpoint is not None:
        flip = np.einsum("ni,ni->n", nrm, np.asarray(viewpoint, float) - x) < 0
    elif away_from is not None:
        flip = np.einsum("ni,ni->n", nrm, x - np.asarray(away_from, float)) < 0
    else:
        raise ValueError("estimate_normals: give viewpoint or away_from")
    nrm[flip] *= -1.0
    return nrm


def cylinder_ls_points_only(points: np.ndarray, axis0: np.ndarray, point0: np.ndarray,
                            radius0: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Points-only least-squares cylinder on orthogonal distances.

    Minimises ``Σ (|(x - p) × a| - r)²`` over an axis direction ``a`` (two
    angles about ``axis0``), a point ``p`` on the axis (two offsets across
    ``axis0`` from ``point0``) and ``r``, with ``scipy.optimize.least_squares``.
    Independent of :mod:`surfid.fit`.

    Returns
    -------
    axis : ndarray, shape (3,)
    point : ndarray, shape (3,)
    radius : float
    """
    from scipy.optimize import least_squares

    x = np.asarray(points, dtype=np.float64)
    a0 = np.asarray(axis0, float) / np.linalg.norm(axis0)
    helper = np.eye(3)[np.argmin(np.abs(a0))]
    e1 = np.cross(a0, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a0, e1)
    p0 = np.asarray(point0, float)

    def unpack(t):
        a = a0 + t[0] * e1 + t[1] * e2
        a = a / np.linalg.norm(a)
        p = p0 + t[2] * e1 + t[3] * e2
        return a, p, t[4]

    def resid(t):
        a, p, r = unpack(t)
        return np.linalg.norm(np.cross(x - p, a), axis=1) - r

    sol = least_squares(resid, np.array([0.0, 0.0, 0.0, 0.0, radius0]),
                        x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    return unpack(sol.x)
