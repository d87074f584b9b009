"""Make ``caixa_subset.pcd`` from pyRANSAC-3D's ``tests/dataset/caixa.ply``.

Usage::

    python tests/fit/peers/data/make_caixa_subset.py caixa.ply OUTPUT.pcd

``caixa.ply`` (binary little-endian PLY written by Open3D: 46 370 vertices,
double x y z and uchar red green blue) is a real depth-camera scan of a box.
This keeps a seeded random 12 000 of its points (x y z only, float32) in a
binary PCD. Deterministic: ``numpy.random.default_rng(SEED)``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from peer_tools import write_pcd_binary

KEEP = 12000
SEED = 20002  # any fixed value


def read_ply_xyz(path: str) -> np.ndarray:
    raw = Path(path).read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    head = raw[:end].decode("ascii")
    if "binary_little_endian" not in head or "property double x" not in head:
        raise ValueError(f"{path}: expected Open3D's binary PLY with double x y z")
    n = int(head.split("element vertex ")[1].split()[0])
    dt = np.dtype([("x", "<f8"), ("y", "<f8"), ("z", "<f8"),
                   ("r", "u1"), ("g", "u1"), ("b", "u1")])
    a = np.frombuffer(raw, dtype=dt, count=n, offset=end)
    return np.column_stack([a["x"], a["y"], a["z"]])


def main(src: str, dst: str) -> None:
    x = read_ply_xyz(src)
    pick = np.sort(np.random.default_rng(SEED).choice(x.shape[0], KEEP, replace=False))
    y = x[pick]
    write_pcd_binary(dst, {"x": y[:, 0], "y": y[:, 1], "z": y[:, 2]},
                     "subset of pyRANSAC-3D tests/dataset/caixa.ply")
    print(f"{x.shape[0]} points; wrote {y.shape[0]} to {dst}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
