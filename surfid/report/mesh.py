"""Meshes of the fitted primitives and of the contact points.

- ``surfaces.glb``: a glTF binary scene with one node per surface (node name =
  the surface's ``name`` in ``report.json``), each primitive bounded to its
  probed extent (:meth:`surfid.fit.primitives.Plane.mesh` and friends: a plane patch
  over the convex hull of the inliers, a cylinder segment over the probed
  angle and length, a spherical cap over the probed directions);
- ``surfaces.ply`` and ``surfaces.stl``: the same triangles in one mesh (PLY
  with a per-face colour per surface);
- ``contacts.ply``: the contact points with their measured normals and a
  colour per surface (binary little-endian PLY written here with numpy: ``double``
  x, y, z, nx, ny, nz and ``uchar`` red, green, blue, the layout open3d writes);
- ``contacts_mesh.ply``: a ball-pivoting reconstruction of densely probed
  areas (open3d), written only when the points cover an area rather than
  lying along probing paths.

Units are metres in the robot base frame. Only ``contacts_mesh.ply`` needs open3d,
and it is imported only when the points do cover an area (the density test is
numpy); open3d needs the system library ``libusb-1.0``; if it cannot be loaded
:func:`import_open3d` raises :class:`Open3DUnavailableError` saying what to install.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from surfid.errors import SurfidError
from surfid.report import FitData

__all__ = [
    "PALETTE",
    "Open3DUnavailableError",
    "import_open3d",
    "surface_meshes",
    "write_contacts",
    "write_surfaces",
]

PALETTE = (
    (0.12, 0.47, 0.71), (1.00, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
    (0.58, 0.40, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.74, 0.74, 0.13),
)
"""Surface colours (RGB in [0, 1]), shared by the meshes, the HTML and the MCAP."""

UNASSIGNED = (0.55, 0.55, 0.55)
"""Colour of contact points that belong to no surface."""


class Open3DUnavailableError(SurfidError):
    """open3d (or a system library it needs) cannot be loaded."""


def import_open3d():
    """Import open3d, or raise a clear :class:`Open3DUnavailableError`.

    open3d's wheel links against ``libusb-1.0.so.0``; on Debian/Ubuntu install
    it with ``apt-get install libusb-1.0-0``.
    """
    try:
        import open3d
    except (ImportError, OSError) as err:
        detail = str(err) or type(err).__name__
        hint = ("the system library libusb-1.0 is missing: install it with "
                "`apt-get install libusb-1.0-0`")
        if "libusb" not in detail and not isinstance(err, OSError):
            hint = ("install open3d (`pip install open3d-cpu`); it also needs the system "
                    "library libusb-1.0 (`apt-get install libusb-1.0-0`)")
        raise Open3DUnavailableError(
            f"open3d cannot be loaded ({detail}); {hint}. It is needed to write "
            "contacts_mesh.ply."
        ) from err
    return open3d


def colour(i: int) -> tuple[float, float, float]:
    """Colour of surface ``i`` (-1: unassigned)."""
    return UNASSIGNED if i < 0 else PALETTE[i % len(PALETTE)]


def surface_meshes(data: FitData, report: Mapping[str, Any] | None = None) -> list[tuple[str, Any]]:
    """``(name, trimesh.Trimesh)`` of every fitted surface, bounded to its probed extent.

    Parameters
    ----------
    data : FitData
    report : mapping, optional
        ``report.json``; gives the surface names (default ``<kind>_<i>``).

    Returns
    -------
    list of (str, trimesh.Trimesh)
        Vertices in metres, base frame; faces oriented outwards.
    """
    names = [s["name"] for s in (report or {}).get("surfaces", [])]
    out = []
    for i, fit in enumerate(data.fits):
        pts = data.inlier_points(i)
        mesh = fit.model.mesh(pts)
        rgba = np.array([*colour(i), 1.0]) * 255
        mesh.visual.face_colors = np.tile(rgba.astype(np.uint8), (len(mesh.faces), 1))
        name = names[i] if i < len(names) else f"{fit.model.kind}_{i}"
        out.append((name, mesh))
    return out


def write_surfaces(outdir: str | Path, data: FitData,
                   report: Mapping[str, Any] | None = None) -> list[Path]:
    """Write ``surfaces.glb``, ``surfaces.ply`` and ``surfaces.stl`` into ``outdir``.

    With no surface, nothing is written and an empty list is returned.

    Returns
    -------
    list of Path
        The files written.
    """
    from surfid._files import atomic_write_bytes

    outdir = Path(outdir)
    meshes = surface_meshes(data, report)
    if not meshes:
        return []
    import trimesh  # already loaded: the primitives' meshes are trimesh objects

    scene = trimesh.Scene()
    for name, mesh in meshes:
        scene.add_geometry(mesh, node_name=name, geom_name=name)
    glb = outdir / "surfaces.glb"
    atomic_write_bytes(glb, scene.export(file_type="glb"))
    merged = trimesh.util.concatenate([m for _, m in meshes])
    ply = outdir / "surfaces.ply"
    atomic_write_bytes(ply, merged.export(file_type="ply", encoding="binary"))
    stl = outdir / "surfaces.stl"
    atomic_write_bytes(stl, merged.export(file_type="stl"))
    return [glb, ply, stl]


def _surface_like(points: NDArray[np.float64], k: int = 12) -> float:
    """Median ratio of the 2nd to the 1st local singular value (0: curve, 1: area)."""
    from scipy.spatial import cKDTree

    m = points.shape[0]
    k = min(k, m)
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    s = np.linalg.svd(nb, compute_uv=False)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = s[:, 1] / s[:, 0]
    return float(np.nanmedian(r))


MIN_MESH_POINTS = 200
"""Fewest contact points for which ``contacts_mesh.ply`` is attempted."""

MIN_AREA_RATIO = 0.3
"""Smallest median local 2nd/1st singular-value ratio for a 'densely probed area'."""


def _colours_u8(labels: NDArray[np.int64]) -> NDArray[np.uint8]:
    """RGB bytes of every point's surface colour, rounded as open3d writes them."""
    table = np.array([UNASSIGNED, *PALETTE], dtype=np.float64)
    lab = np.asarray(labels, dtype=np.int64)
    idx = np.where(lab < 0, 0, lab % len(PALETTE) + 1)
    return np.round(np.clip(table[idx], 0.0, 1.0) * 255.0).astype(np.uint8)


def point_cloud_ply(points: NDArray[np.float64], normals: NDArray[np.float64],
                    rgb: NDArray[np.uint8]) -> bytes:
    """Binary little-endian PLY of points with normals and colours.

    Vertex properties ``double x, y, z, nx, ny, nz`` and ``uchar red, green,
    blue`` (open3d's own layout, so every reader open3d's files work with
    reads it).
    """
    p = np.asarray(points, dtype="<f8").reshape(-1, 3)
    rec = np.empty(p.shape[0], dtype=[("p", "<f8", (3,)), ("n", "<f8", (3,)),
                                      ("c", "u1", (3,))])
    rec["p"] = p
    rec["n"] = np.asarray(normals, dtype="<f8").reshape(-1, 3)
    rec["c"] = np.asarray(rgb, dtype=np.uint8).reshape(-1, 3)
    header = ("ply\nformat binary_little_endian 1.0\ncomment Created by surfid\n"
              f"element vertex {p.shape[0]}\n"
              + "".join(f"property double {a}\n" for a in ("x", "y", "z", "nx", "ny", "nz"))
              + "property uchar red\nproperty uchar green\nproperty uchar blue\n"
              "end_header\n")
    return header.encode("ascii") + rec.tobytes()


def voxel_down_sample(points: NDArray[np.float64], voxel: float) -> NDArray[np.float64]:
    """Mean of the points in each cube of side ``voxel`` (open3d's ``voxel_down_sample``).

    The grid starts half a voxel below the points' minimum, as open3d's does;
    the cells come out in lexicographic order of their indices.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if p.shape[0] == 0:
        return p.copy()
    lo = p.min(axis=0) - 0.5 * voxel
    keys = np.floor((p - lo) / voxel).astype(np.int64)
    dims = keys.max(axis=0) + 1
    if float(np.prod(dims.astype(np.float64))) < 2.0**62:  # one int64 key per cell
        flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
        _, inverse, counts = np.unique(flat, return_inverse=True, return_counts=True)
    else:
        _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    sums = np.stack([np.bincount(inverse, weights=p[:, k], minlength=counts.size)
                     for k in range(3)], axis=1)
    return sums / counts[:, None]


def write_contacts(outdir: str | Path, data: FitData, *,
                   mesh: bool = True) -> tuple[list[Path], list[str]]:
    """Write ``contacts.ply`` (points, normals, colours) and maybe ``contacts_mesh.ply``.

    Parameters
    ----------
    outdir : path-like
    data : FitData
    mesh : bool
        Attempt the ball-pivoting reconstruction ``contacts_mesh.ply``; it is
        made only for at least :data:`MIN_MESH_POINTS` points that cover an
        area (median local singular-value ratio >= :data:`MIN_AREA_RATIO`).

    Returns
    -------
    files : list of Path
    skipped : list of str
        Why ``contacts_mesh.ply`` (or ``contacts.ply``, with no points) was
        not written, for the report's warnings.

    Raises
    ------
    Open3DUnavailableError
        If the points cover an area (``contacts_mesh.ply`` is due) and open3d
        cannot be loaded.
    """
    from surfid._files import atomic_write_bytes

    outdir = Path(outdir)
    p = np.asarray(data.points_base, dtype=np.float64)
    if p.shape[0] == 0:
        return [], ["contacts.ply not written: no contact points"]
    path = outdir / "contacts.ply"
    atomic_write_bytes(path, point_cloud_ply(p, data.normals_base, _colours_u8(data.labels)))
    files, skipped = [path], []
    if not mesh:
        return files, skipped
    if p.shape[0] < MIN_MESH_POINTS:
        skipped.append(f"contacts_mesh.ply skipped: {p.shape[0]} contact points, "
                       f"need at least {MIN_MESH_POINTS} for a surface reconstruction")
        return files, skipped
    # thin dense runs of samples along the path before judging the density
    voxel = _voxel(p)
    dp = voxel_down_sample(p, voxel)
    ratio = _surface_like(dp) if dp.shape[0] >= 12 else 0.0
    if ratio < MIN_AREA_RATIO:
        skipped.append(
            "contacts_mesh.ply skipped: the contact points lie along probing paths, not "
            f"over a densely probed area (local spread ratio {ratio:.2f} < {MIN_AREA_RATIO})")
        return files, skipped
    mpath = _ball_pivoting(outdir, p, np.array(data.normals_base, dtype=np.float64),
                           np.array([colour(int(i)) for i in data.labels]), voxel)
    if mpath is None:
        skipped.append("contacts_mesh.ply skipped: ball pivoting produced no triangles")
        return files, skipped
    files.append(mpath)
    return files, skipped


def _ball_pivoting(outdir: Path, p: NDArray[np.float64], normals: NDArray[np.float64],
                   colours: NDArray[np.float64], voxel: float) -> Path | None:
    """``contacts_mesh.ply`` by open3d's ball pivoting on the thinned points, or None."""
    o3d = import_open3d()
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.array(p, dtype=np.float64))  # writeable copies
    pcd.normals = o3d.utility.Vector3dVector(normals)
    pcd.colors = o3d.utility.Vector3dVector(colours)
    down = pcd.voxel_down_sample(voxel)
    dist = np.asarray(down.compute_nearest_neighbor_distance())
    r = float(np.median(dist))
    radii = o3d.utility.DoubleVector([1.5 * r, 3.0 * r, 6.0 * r])
    tri = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(down, radii)
    if len(tri.triangles) == 0:
        return None
    mpath = outdir / "contacts_mesh.ply"
    if not o3d.io.write_triangle_mesh(str(mpath), tri, write_ascii=False):
        raise SurfidError(f"{mpath}: open3d could not write the mesh")
    return mpath


def _voxel(p: NDArray[np.float64]) -> float:
    """Voxel size [m] for thinning: 1/200 of the bounding-box diagonal, at least 0.5 mm."""
    diag = float(np.linalg.norm(np.ptp(p, axis=0)))
    return max(diag / 200.0, 5e-4)
