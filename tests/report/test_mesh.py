"""surfaces.glb / .ply / .stl and contacts.ply against report.json."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from surfid.fit.primitives import Cylinder, Plane, Sphere


def _model(s):
    if s["kind"] == "plane":
        return Plane(normal=s["normal"], offset=s["offset_m"])
    if s["kind"] == "cylinder":
        return Cylinder(axis_point=s["axis_point_m"], axis_direction=s["axis_direction"],
                        radius=s["radius_m"])
    return Sphere(center=s["center_m"], radius=s["radius_m"])


@pytest.mark.parametrize("which", ["fitted", "fitted_sphere"])
def test_glb_nodes_lie_on_the_reported_surfaces(which, request):
    import trimesh

    result, report, _ = request.getfixturevalue(which)
    scene = trimesh.load(result.outdir / "surfaces.glb", force="scene")
    names = [s["name"] for s in report["surfaces"]]
    assert sorted(scene.graph.nodes_geometry) == sorted(names)
    for s in report["surfaces"]:
        mesh = scene.geometry[s["name"]]
        transform, _ = scene.graph[s["name"]]
        verts = trimesh.transform_points(mesh.vertices, transform)
        d = _model(s).signed_distance(verts)
        np.testing.assert_allclose(d, 0.0, atol=1e-6)
        # bounded to the probed region
        if s["kind"] == "sphere":  # a cap around the probed directions
            c = np.array(s["center_m"])
            axis = np.array(s["extent"]["centroid_m"]) - c
            axis /= np.linalg.norm(axis)
            u = (verts - c) / np.linalg.norm(verts - c, axis=1, keepdims=True)
            ang = np.arccos(np.clip(u @ axis, -1.0, 1.0))
            assert ang.max() <= s["extent"]["half_angle_rad"] + 0.05
            assert ang.max() >= s["extent"]["half_angle_rad"] - 0.05
        else:  # inside the inliers' box (plus a margin)
            lo = np.array(s["extent"]["bbox_min_m"]) - 0.02
            hi = np.array(s["extent"]["bbox_max_m"]) + 0.02
            assert np.all((verts >= lo) & (verts <= hi))
        # faces point out of the material (towards the tool)
        centres = trimesh.transform_points(mesh.triangles_center, transform)
        normals = mesh.face_normals @ np.asarray(transform)[:3, :3].T
        out = _model(s).normal_at(centres)
        assert np.all(np.einsum("ij,ij->i", normals, out) > 0.99)


def test_plane_patch_covers_the_probed_extent(fitted):
    import trimesh

    result, report, _ = fitted
    s = report["surfaces"][0]
    mesh = trimesh.load(result.outdir / "surfaces.ply")
    size = np.ptp(mesh.vertices, axis=0)
    probed = np.array(s["extent"]["bbox_max_m"]) - np.array(s["extent"]["bbox_min_m"])
    np.testing.assert_allclose(size, probed, atol=2e-3)
    stl = trimesh.load(result.outdir / "surfaces.stl")
    assert len(stl.faces) == len(mesh.faces)


def test_contacts_ply_has_points_and_normals(fitted):
    import open3d as o3d

    result, report, _ = fitted
    pcd = o3d.io.read_point_cloud(str(result.outdir / "contacts.ply"))
    pts = np.asarray(pcd.points)
    nrm = np.asarray(pcd.normals)
    assert pts.shape == (report["contact"]["n_points"], 3)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(pts, result.data.points_base, atol=1e-9)
    s = report["surfaces"][0]
    inl = np.asarray(result.fits[0].inliers)
    d = _model(s).signed_distance(pts[inl])
    w = result.data.weights[inl]  # rms_m is weighted like the fit
    assert np.sqrt(np.sum(w * d**2) / np.sum(w)) == pytest.approx(s["rms_m"], rel=1e-6)
    assert np.all(nrm[inl] @ np.asarray(s["normal"]) > np.cos(np.radians(25)))
    assert pcd.has_colors()


def test_contacts_mesh_skipped_for_paths_and_said_so(fitted):
    result, report, _ = fitted
    assert not (result.outdir / "contacts_mesh.ply").exists()
    assert any("contacts_mesh.ply skipped" in w["message"] for w in report["warnings"])


def test_contacts_mesh_for_a_densely_probed_area(tmp_path):
    import open3d as o3d

    from surfid.report import FitData
    from surfid.report.mesh import write_contacts

    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.05, 0.05, (3000, 2))
    pts = np.column_stack([xy, np.zeros(3000)])
    data = FitData(t=np.zeros(1), run=np.zeros(1), q=np.zeros((1, 6)), normal_force=np.zeros(1),
                   raw_normal_force=np.zeros(1), used=np.zeros(1, bool),
                   tcp_base=np.zeros((1, 3)), points_base=pts,
                   normals_base=np.tile([0.0, 0.0, 1.0], (3000, 1)), point_time=np.zeros(3000),
                   point_run=np.zeros(3000), force_base=np.zeros((3000, 3)),
                   weights=np.ones(3000))
    files, skipped = write_contacts(tmp_path, data)
    assert [f.name for f in files] == ["contacts.ply", "contacts_mesh.ply"], skipped
    mesh = o3d.io.read_triangle_mesh(str(tmp_path / "contacts_mesh.ply"))
    assert len(mesh.triangles) > 100
    assert np.abs(np.asarray(mesh.vertices)[:, 2]).max() < 1e-9


def test_missing_open3d_names_libusb(monkeypatch):
    from surfid.errors import SurfidError
    from surfid.report.mesh import Open3DUnavailableError, import_open3d

    monkeypatch.setitem(sys.modules, "open3d", None)  # makes `import open3d` raise ImportError
    with pytest.raises(Open3DUnavailableError, match=r"libusb-1\.0-0") as info:
        import_open3d()
    assert isinstance(info.value, SurfidError)
    assert "apt-get install libusb-1.0-0" in str(info.value)


def test_open3d_oserror_names_libusb(monkeypatch):
    import builtins

    from surfid.report.mesh import Open3DUnavailableError, import_open3d

    real_import = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "open3d":
            raise OSError("libusb-1.0.so.0: cannot open shared object file: No such file")
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "open3d", raising=False)
    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(Open3DUnavailableError,
                       match=r"libusb-1\.0\.so\.0.*apt-get install libusb-1\.0-0"):
        import_open3d()


def _cloud(seed: int, n: int = 2000):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(n, 3)) * [0.05, 0.02, 0.001] + [0.6, -0.1, 0.9]
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    rgb = rng.integers(0, 256, size=(n, 3)).astype(np.uint8)
    return pts, nrm, rgb


def test_contacts_ply_bytes_are_those_open3d_writes(tmp_path):
    import open3d as o3d

    from surfid.report.mesh import point_cloud_ply

    pts, nrm, rgb = _cloud(3)
    mine = point_cloud_ply(pts, nrm, rgb)
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(pts)
    pcd.normals = o3d.utility.Vector3dVector(nrm)
    pcd.colors = o3d.utility.Vector3dVector(rgb / 255.0)
    ref = tmp_path / "ref.ply"
    assert o3d.io.write_point_cloud(str(ref), pcd, write_ascii=False)
    theirs = ref.read_bytes()

    def split(b):
        i = b.index(b"end_header\n") + len(b"end_header\n")
        lines = [ln for ln in b[:i].split(b"\n") if not ln.startswith(b"comment")]
        return lines, b[i:]

    assert split(mine) == split(theirs)
    # and readers take it: open3d and trimesh
    path = tmp_path / "mine.ply"
    path.write_bytes(mine)
    back = o3d.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(np.asarray(back.points), pts)
    np.testing.assert_array_equal(np.asarray(back.normals), nrm)
    np.testing.assert_allclose(np.asarray(back.colors) * 255.0, rgb, atol=1e-9)
    import trimesh

    cloud = trimesh.load(path)
    np.testing.assert_array_equal(np.asarray(cloud.vertices), pts)


@pytest.mark.parametrize("seed, voxel", [(0, 0.004), (1, 0.0005), (2, 0.03)])
def test_voxel_down_sample_agrees_with_open3d(seed, voxel):
    import open3d as o3d

    from surfid.report.mesh import voxel_down_sample

    pts, _, _ = _cloud(seed)
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(pts)
    ref = np.asarray(pcd.voxel_down_sample(voxel).points)
    got = voxel_down_sample(pts, voxel)
    assert got.shape == ref.shape
    order = lambda a: a[np.lexsort(a.T[::-1])]  # noqa: E731  (open3d's order is a hash map's)
    np.testing.assert_allclose(order(got), order(ref), rtol=0, atol=1e-15)


def test_contacts_ply_along_paths_needs_no_open3d(fitted, tmp_path, monkeypatch):
    from surfid.report.mesh import write_contacts

    result, _report, _ = fitted
    monkeypatch.setitem(sys.modules, "open3d", None)  # `import open3d` would raise
    files, skipped = write_contacts(tmp_path, result.data)
    assert [f.name for f in files] == ["contacts.ply"]
    assert skipped and "probing paths" in skipped[0]
    assert (tmp_path / "contacts.ply").read_bytes() == (
        result.outdir / "contacts.ply").read_bytes()
