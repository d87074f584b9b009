"""Work-cell calibration: frame conventions, uncertainty, nominal comparison, writers, CLI."""

from __future__ import annotations

import json
import math
import re
import tomllib

import numpy as np
import pytest

from surfid.cell.files import cell_toml, rapid_module, read_cell, ros2_launch_py, ros2_static_yaml
from surfid.cell.frames import (
    NominalError,
    NominalSurface,
    compare_to_nominal,
    frame_axes,
    load_nominal,
    match_nominal,
    object_frame,
    rotation_vector,
)
from surfid.fit.primitives import Cylinder, Plane, Sphere
from surfid.transforms import matrix_from_quaternion
from tests.report.synth import write_synthetic


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


# --------------------------------------------------------------------------
# conventions


def test_plane_frame_convention(rng):
    n = np.array([1.0, 1.0, 0.0]) / math.sqrt(2)
    plane = Plane(normal=n, offset=0.9)
    # points elongated along base z on the plane
    u = np.array([0.0, 0.0, 1.0])
    v = np.cross(n, u)
    p0 = 0.9 * n
    pts = p0 + rng.uniform(-0.2, 0.2, (300, 1)) * u + rng.uniform(-0.05, 0.05, (300, 1)) * v
    f = frame_axes(plane, pts)
    np.testing.assert_allclose(f[:3, 2], n, atol=1e-12)  # z: outward normal
    c = pts.mean(axis=0)
    np.testing.assert_allclose(f[:3, 3], c - (n @ c - 0.9) * n, atol=1e-12)  # projected centroid
    assert abs(f[:3, 0] @ u) > 0.99 and f[:3, 0] @ u > 0  # x: principal direction, sign +
    np.testing.assert_allclose(f[:3, :3].T @ f[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(f[:3, :3]) == pytest.approx(1.0)


def test_cylinder_frame_convention():
    cyl = Cylinder(axis_point=[0.0, 0.83, 1.585], axis_direction=[1.0, 0.0, 0.0], radius=0.4)
    pts = np.array([[0.1, 0.43, 1.585], [-0.1, 0.45, 1.6], [0.05, 0.44, 1.55]])
    f = frame_axes(cyl, pts)
    np.testing.assert_allclose(f[:3, 2], [1.0, 0.0, 0.0])
    c = pts.mean(axis=0)
    np.testing.assert_allclose(f[:3, 3], [c[0], 0.83, 1.585], atol=1e-12)
    radial = c - f[:3, 3]
    np.testing.assert_allclose(f[:3, 0], radial / np.linalg.norm(radial), atol=1e-12)


def test_sphere_frame_has_base_axes():
    f = frame_axes(Sphere(center=[0.5, 0.2, 1.0], radius=0.1), [[0.5, 0.1, 1.0]])
    np.testing.assert_allclose(f, [[1, 0, 0, 0.5], [0, 1, 0, 0.2], [0, 0, 1, 1.0], [0, 0, 0, 1]])


def test_quaternion_is_xyzw_rep103():
    plane = Plane(normal=[0.0, 0.0, 1.0], offset=0.0)
    f = object_frame(plane, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.1, 0.0]])
    q = f.quaternion_xyzw
    np.testing.assert_allclose(matrix_from_quaternion(q), f.object2base[:3, :3], atol=1e-12)
    assert q[3] >= 0


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.3, 2.0, math.pi - 1e-7])
def test_rotation_vector_round_trip(angle, rng):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    r = _rot(axis, angle)
    v = rotation_vector(r)
    np.testing.assert_allclose(np.linalg.norm(v), angle, atol=1e-6)
    if angle > 1e-6:
        np.testing.assert_allclose(_rot(v, np.linalg.norm(v)), r, atol=1e-6)


# --------------------------------------------------------------------------
# uncertainty


def test_frame_stderr_matches_monte_carlo(rng):
    """Propagated frame standard errors agree with sampling the local parameters."""
    from surfid.cell.frames import _pose_delta
    from surfid.fit.local import model_from_local

    model = Plane(normal=[0.0, -1.0, 0.2], offset=-0.4)
    pts = model.project(rng.uniform([0.6, 0.3, 1.4], [1.0, 0.5, 1.7], (400, 3)))
    fit_frame = model.frame(pts)
    cov = np.diag([4e-6, 1e-6, 2.5e-7])
    f = object_frame(model, pts, covariance=cov, fit_frame=fit_frame)
    samples = rng.multivariate_normal(np.zeros(3), cov, size=4000)
    base = f.object2base
    deltas = np.array([
        _pose_delta(base, frame_axes(model_from_local("plane", th, fit_frame), pts.mean(axis=0),
                                     principal=base[:3, 0]))
        for th in samples])
    sd = deltas.std(axis=0)
    np.testing.assert_allclose(f.position_stderr[2], sd[2], rtol=0.08)
    np.testing.assert_allclose(f.rotation_stderr[:2], sd[3:5], rtol=0.08)
    assert np.isnan(f.position_stderr[:2]).all() and np.isnan(f.rotation_stderr[2])
    assert f.free_axes == ("x", "y", "rz")


# --------------------------------------------------------------------------
# nominal


def test_load_nominal_own_format_mm_and_m(tmp_path):
    p = tmp_path / "nominal.toml"
    p.write_text(
        '[[surface]]\nname = "board"\nkind = "plane"\nnormal = [0, -2, 0]\npoint_mm = [0, 430, 0]\n'
        '[[surface]]\nname = "drum"\nkind = "cylinder"\naxis_point_m = [0, 0.83, 1.585]\n'
        'axis_direction = [1, 0, 0]\nradius_mm = 400\n'
        '[[surface]]\nkind = "sphere"\ncenter_mm = [850, 680, 1585]\nradius_m = 0.25\n',
        encoding="utf-8")
    noms = load_nominal(p)
    assert [n.name for n in noms] == ["board", "drum", "sphere_2"]
    np.testing.assert_allclose(noms[0].model.normal, [0, -1, 0])
    assert noms[0].model.offset == pytest.approx(-0.43)
    assert noms[1].model.radius == pytest.approx(0.4)
    np.testing.assert_allclose(noms[2].model.center, [0.85, 0.68, 1.585])


def test_load_nominal_accepts_simulator_scenes(robot, tmp_path):
    from surfid.sim.scene import load_scene

    noms = load_nominal("cylinder", robot=robot)
    truth = load_scene("cylinder", robot).surfaces[0].primitive
    assert noms[0].name == "drum"
    np.testing.assert_allclose(noms[0].model.axis_point, truth.axis_point)
    # a scene file (positions relative to the start TCP) works as it is
    from importlib import resources

    text = resources.files("surfid.sim").joinpath("data", "plane.toml").read_text("utf-8")
    p = tmp_path / "scene.toml"
    p.write_text(text, encoding="utf-8")
    plane = load_nominal(p, robot=robot)[0].model
    want = load_scene("plane", robot).surfaces[0].primitive
    np.testing.assert_allclose(plane.normal, want.normal)
    assert plane.offset == pytest.approx(want.offset)



def test_scene_files_are_read_by_the_cell_stage_without_the_simulator(tmp_path):
    """Nominals from scene files need nothing of surfid.sim; the simulator shares the reader."""
    import subprocess
    import sys

    code = ("import sys\n"
            "from surfid.cell.nominal import load_nominal\n"
            "noms = load_nominal('multi')\n"
            "assert [n.name for n in noms] == ['upper_face', 'lower_face', 'post'], noms\n"
            "assert not [m for m in sys.modules if m.startswith('surfid.sim')]\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)

    from surfid.cell import scene_file
    from surfid.sim import scene

    assert scene.SceneFileError is scene_file.SceneFileError
    assert scene.bundled_scenes is scene_file.bundled_scenes
    sim_scene = scene.load_scene("multi")
    layout = scene_file.load_layout("multi")
    assert isinstance(sim_scene, scene.Scene) and type(layout) is scene_file.SceneLayout
    assert all(isinstance(s, scene.SceneSurface) for s in sim_scene.surfaces)
    assert json.dumps(layout.to_dict()) == json.dumps(sim_scene.to_dict())
    # a bad scene file is a bad nominal file, with the scene reader's message
    bad = tmp_path / "bad.toml"
    bad.write_text("format_version = 1\n[[surface]]\nkind = 'sphere'\ncenter_mm = [0, 0, 0]\n"
                   "radius_mm = 5\nfriction = 'x'\n", encoding="utf-8")
    with pytest.raises(NominalError, match=r"bad\.toml: surface\[0\]\.friction: expected a number"):
        load_nominal(bad)


def test_load_nominal_accepts_truth_json(tmp_path):
    truth = {"format": "surfid-sim-truth", "scene": {"name": "s", "surfaces": [
        {"name": "ball", "primitive": {"kind": "sphere", "center": [1, 2, 3], "radius": 0.2}}]}}
    p = tmp_path / "LOG.truth.json"
    p.write_text(json.dumps(truth), encoding="utf-8")
    [n] = load_nominal(p)
    assert n.name == "ball" and n.model.radius == 0.2


@pytest.mark.parametrize("text, match", [
    ('[[surface]]\nkind = "torus"\n',
     r"surface\[0\]\.kind: expected 'plane', 'cylinder' or 'sphere'"),
    ('[[surface]]\nkind = "plane"\npoint_mm = [0, 0, 0]\n', r"surface\[0\]\.normal: missing"),
    ('[[surface]]\nkind = "sphere"\ncenter_mm = [0, 0]\nradius_mm = 3\n',
     r"surface\[0\]\.center_mm: expected 3 finite numbers"),
    ('[[surface]]\nkind = "cylinder"\naxis_point_mm = [0, 0, 0]\n',
     r"a cylinder needs axis_point_mm, axis_direction and radius_mm"),
    ('title = 3\n', r"expected \[\[surface\]\] tables"),
    ('[[surface]\n', r"not valid TOML"),
])
def test_load_nominal_errors_name_file_and_key(tmp_path, text, match):
    p = tmp_path / "bad.toml"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(NominalError, match=match) as info:
        load_nominal(p)
    assert str(p) in str(info.value)


def test_load_nominal_missing_file(tmp_path):
    with pytest.raises(NominalError, match=r"missing\.toml: cannot read the nominal file"):
        load_nominal(tmp_path / "missing.toml")


def test_compare_plane_tilt_and_offset():
    nom = NominalSurface(name="board", model=Plane(normal=[0, -1, 0], offset=-0.43))
    tilt = math.radians(2.0)
    n = _rot([0, 0, 1], tilt) @ np.array([0.0, -1.0, 0.0])
    point = np.array([0.85, 0.433, 1.585])
    fit = Plane.from_point_normal(point, n)
    d = compare_to_nominal(fit, point[None], nom)
    assert d["tilt_rad"] == pytest.approx(tilt)
    assert d["offset_m"] == pytest.approx(-0.003)  # 3 mm further from the robot (-y normal)
    assert np.linalg.norm(d["frame_delta"]["rotation_rad"]) == pytest.approx(tilt)
    assert d["frame_delta"]["position_m"][2] == pytest.approx(-0.003, abs=1e-9)


def test_compare_cylinder_and_sphere():
    nom = NominalSurface(name="drum", model=Cylinder(axis_point=[0, 0.83, 1.585],
                                                     axis_direction=[1, 0, 0], radius=0.4))
    a = _rot([0, 0, 1], 0.01) @ np.array([1.0, 0, 0])
    fit = Cylinder(axis_point=[0, 0.835, 1.585], axis_direction=a, radius=0.398)
    pts = np.array([[0.0, 0.437, 1.585]])
    d = compare_to_nominal(fit, pts, nom)
    assert d["tilt_rad"] == pytest.approx(0.01, rel=1e-6)
    assert d["radius_diff_m"] == pytest.approx(-0.002)
    # the fitted axis point nearest the probed centroid sits 5 mm from the nominal axis,
    # less the tilt's effect over the 4 mm it moves along the tilted axis
    assert d["axis_shift_m"] == pytest.approx(0.005, rel=1e-2)
    snom = NominalSurface(name="ball", model=Sphere(center=[0, 0, 0], radius=0.1))
    ds = compare_to_nominal(Sphere(center=[0.003, 0, 0.004], radius=0.101), [[0, 0, 0.1]], snom)
    assert ds["center_shift_m"] == pytest.approx(0.005)
    assert ds["radius_diff_m"] == pytest.approx(0.001)


def test_match_nominal_same_kind_nearest():
    noms = [NominalSurface(name="far", model=Plane(normal=[0, 0, 1], offset=1.0)),
            NominalSurface(name="near", model=Plane(normal=[0, 0, 1], offset=0.01)),
            NominalSurface(name="ball", model=Sphere(center=[0, 0, 0], radius=0.1))]
    fit = Plane(normal=[0, 0, 1], offset=0.0)
    assert match_nominal(fit, [0, 0, 0], noms).name == "near"
    assert match_nominal(Cylinder(axis_point=[0, 0, 0], axis_direction=[1, 0, 0], radius=1),
                         [0, 0, 1], noms) is None


# --------------------------------------------------------------------------
# writers


@pytest.fixture
def frames(rng):
    plane = Plane(normal=[0.0, -1.0, 0.0], offset=-0.43)
    pts = plane.project(rng.uniform([0.7, 0.4, 1.45], [1.0, 0.45, 1.7], (100, 3)))
    ball = Sphere(center=[0.85, 0.68, 1.585], radius=0.25)
    cov = np.diag([1e-6, 1e-6, 1e-8])
    return [object_frame(plane, pts, name="white board", covariance=cov,
                         fit_frame=plane.frame(pts)),
            object_frame(ball, [[0.85, 0.43, 1.585]], name="ball")]


def test_rapid_wobjdata_and_loaddata(frames, robot):
    text = rapid_module(frames, payload={"mass_kg": 7.0, "cog_m": [0.0, 0.0, 0.139],
                                         "sensor2flange": robot.sensor.sensor2flange()},
                        module_name="Cell")
    assert text.startswith("MODULE Cell\n") and text.rstrip().endswith("ENDMODULE")
    num = r"(-?[0-9.]+)"
    pat = re.compile(r'PERS wobjdata (\w+) := \[FALSE, TRUE, "", \[\[' + ", ".join([num] * 3)
                     + r"\], \[" + ", ".join([num] * 4)
                     + r"\]\], \[\[0, 0, 0\], \[1, 0, 0, 0\]\]\];")
    found = pat.findall(text)
    assert [f[0] for f in found] == ["wobj_white_board", "wobj_ball"]
    for f, frame in zip(found, frames, strict=True):
        pos = np.array(f[1:4], dtype=float)
        q1234 = np.array(f[4:8], dtype=float)
        np.testing.assert_allclose(pos, frame.position * 1e3, atol=1e-3)
        x, y, z, w = frame.quaternion_xyzw
        np.testing.assert_allclose(q1234, [w, x, y, z], atol=1e-9)  # RAPID: q1 = w
        assert np.linalg.norm(q1234) == pytest.approx(1.0, abs=1e-8)
    m = re.search(r"PERS loaddata load_surfid := \[" + num + r", \[" + ", ".join([num] * 3)
                  + r"\], \[1, 0, 0, 0\], 0, 0, 0\];", text)
    assert m and float(m.group(1)) == 7.0
    np.testing.assert_allclose(np.array(m.groups()[1:], float), [0.0, 0.0, 139.0], atol=1e-3)
    assert all(len(line) < 200 for line in text.splitlines())


def test_cell_toml_round_trip(frames, tmp_path):
    text = cell_toml(frames, robot="irb2000", payload={"mass_kg": 7.0, "cog_m": [0, 0, 0.139]},
                     sources=["a.txt"], comments=["a note"])
    p = tmp_path / "cell.toml"
    p.write_text(text, encoding="utf-8")
    doc = read_cell(p)
    assert doc["schema_version"] == "1.0" and doc["robot"] == "irb2000"
    assert doc["payload"]["mass_kg"] == 7.0
    assert [o["name"] for o in doc["object"]] == ["white_board", "ball"]
    for o, f in zip(doc["object"], frames, strict=True):
        np.testing.assert_allclose(o["matrix"], f.object2base)
        np.testing.assert_allclose(o["quaternion_xyzw"], f.quaternion_xyzw)
        np.testing.assert_array_equal(np.isnan(o["position_stderr_m"]), np.isnan(f.position_stderr))
        assert o["surface"]["kind"] == f.kind
    assert "# a note" in text


def test_ros2_yaml_and_launch(frames):
    import yaml
    doc = yaml.safe_load(ros2_static_yaml(frames))
    entries = doc["static_transforms"]
    assert [e["child_frame"] for e in entries] == ["white_board", "ball"]
    for e, f in zip(entries, frames, strict=True):
        assert e["parent_frame"] == "base"
        r = e["rotation"]
        np.testing.assert_allclose([r["x"], r["y"], r["z"], r["w"]], f.quaternion_xyzw)
        t = e["translation"]
        np.testing.assert_allclose([t["x"], t["y"], t["z"]], f.position)
    code = ros2_launch_py(frames)
    compile(code, "cell.launch.py", "exec")
    assert code.count("static_transform_publisher") == 2 and "--child-frame-id" in code


# --------------------------------------------------------------------------
# CLI (the lead attaches the command to `surfid calibrate`)


def test_workcell_command(robot, tmp_path, runner):
    from surfid.cli.workcell import workcell

    log = tmp_path / "plane.txt"
    truth = write_synthetic(log, robot, "plane")
    nominal = tmp_path / "nominal.toml"
    point = truth.project([[0.85, 0.0, 1.585]])[0] * 1e3
    nominal.write_text(f'[[surface]]\nname = "whiteboard"\nkind = "plane"\n'
                       f"normal = {truth.normal.tolist()}\npoint_mm = {point.tolist()}\n",
                       encoding="utf-8")
    out = tmp_path / "cell.toml"
    res = runner.invoke(workcell, [str(log), "-o", str(out), "--nominal", str(nominal),
                                   "--rapid", str(tmp_path / "cell.mod"),
                                   "--ros2", str(tmp_path / "cell_tf.yaml"), "--kinds", "plane"])
    assert res.exit_code == 0, res.output
    assert "whiteboard (plane)" in res.output and "vs nominal: tilt" in res.output
    doc = tomllib.loads(out.read_text(encoding="utf-8"))
    [obj] = doc["object"]
    assert obj["name"] == "whiteboard"
    np.testing.assert_allclose(obj["matrix"][1][2], -1.0, atol=1e-3)  # z along -y
    assert abs(obj["nominal"]["tilt_rad"]) < math.radians(0.2)
    assert abs(obj["nominal"]["offset_m"]) < 1e-3
    assert "PERS wobjdata wobj_whiteboard" in (tmp_path / "cell.mod").read_text()
    assert "child_frame: whiteboard" in (tmp_path / "cell_tf.yaml").read_text()
    # existing outputs are not overwritten without --overwrite
    res = runner.invoke(workcell, [str(log), "-o", str(out)])
    assert res.exit_code != 0 and "exists (use --overwrite" in str(res.exception or res.output)


def test_workcell_from_report_json(fitted_report_path, tmp_path, runner):
    from surfid.cli.workcell import workcell

    out = tmp_path / "cell.toml"
    res = runner.invoke(workcell, [str(fitted_report_path), "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    report = json.loads(fitted_report_path.read_text())
    assert len(data["frames"]) == len(report["surfaces"])
    np.testing.assert_allclose(data["frames"][0]["matrix"],
                               report["surfaces"][0]["frame"]["matrix"])


@pytest.fixture
def fitted_report_path(robot, tmp_path):
    """A report.json written by identify() (no other outputs needed here)."""
    from surfid.pipeline import identify

    log = tmp_path / "plane.txt"
    write_synthetic(log, robot, "plane", duration=6.0)
    result = identify(log, robot=robot, kinds=["plane"])
    p = tmp_path / "report.json"
    p.write_text(json.dumps(result.report), encoding="utf-8")
    return p
