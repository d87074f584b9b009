"""Make ``table_mug_crop.pcd`` from PCL's ``test/table_scene_mug_stereo_textured.pcd``.

Usage::

    python tests/fit/peers/data/make_mug_crop.py ORIGINAL.pcd OUTPUT.pcd

Steps (see README.md in this folder):

1. read the organized 640 x 480 cloud (``binary_compressed``) and drop the
   points with a NaN coordinate (307 200 -> 209 280 points);
2. keep 0 < z < 1.5 m, the pass-through filter of PCL's cylinder-segmentation
   tutorial (-> 139 897 points: the table and the mug);
3. estimate a normal for every point from its 50 nearest neighbours (PCA, as
   the tutorial's ``NormalEstimation`` with ``setKSearch(50)``), oriented
   towards the camera at the origin (PCL's viewpoint convention), on this
   full-density cloud;
4. keep every point within ``KEEP_RADIUS`` of the line the tutorial reports as
   the mug's axis (full density around the mug: the mug and the table round
   it) and a seeded random ``1/THIN`` of the points farther out (table only);
5. write x y z normal_x normal_y normal_z as float32 in a binary PCD.

Deterministic: the subsample uses ``numpy.random.default_rng(SEED)``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from peer_tools import estimate_normals, read_pcd, write_pcd_binary

# the tutorial's cylinder: point on axis, direction (only used to crop)
AXIS_POINT = np.array([0.0585808, 0.279481, 0.900414])
AXIS_DIR = np.array([-0.0129607, -0.843949, -0.536267])
KEEP_RADIUS = 0.10  # [m]
THIN = 6
SEED = 20001  # any fixed value
K_NORMALS = 50


def main(src: str, dst: str) -> None:
    f = read_pcd(src)
    xyz = np.column_stack([f["x"], f["y"], f["z"]]).astype(np.float64)
    xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
    xyz = xyz[(xyz[:, 2] > 0.0) & (xyz[:, 2] < 1.5)]
    nrm = estimate_normals(xyz, K_NORMALS, viewpoint=np.zeros(3))
    a = AXIS_DIR / np.linalg.norm(AXIS_DIR)
    dist = np.linalg.norm(np.cross(xyz - AXIS_POINT, a), axis=1)
    rng = np.random.default_rng(SEED)
    keep = (dist < KEEP_RADIUS) | (rng.random(xyz.shape[0]) < 1.0 / THIN)
    x, nn = xyz[keep], nrm[keep]
    cols = {"x": x[:, 0], "y": x[:, 1], "z": x[:, 2],
            "normal_x": nn[:, 0], "normal_y": nn[:, 1], "normal_z": nn[:, 2]}
    write_pcd_binary(dst, cols, "crop of PCL table_scene_mug_stereo_textured.pcd")
    near = int(np.count_nonzero(dist[keep] < KEEP_RADIUS))
    print(f"{xyz.shape[0]} points after pass-through; wrote {x.shape[0]} "
          f"({near} within {KEEP_RADIUS} m of the axis) to {dst}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
