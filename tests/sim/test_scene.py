"""Scene files: the thesis scenes, the TOML format and its errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from surfid.fit.primitives import Cylinder, Plane, Sphere
from surfid.robot import forward_kinematics
from surfid.sim import (
    THESIS_START,
    RectBounds,
    Scene,
    SceneFileError,
    SceneSurface,
    bundled_scenes,
    load_scene,
    scene_from_toml,
)


@pytest.fixture(scope="module")
def start_tcp(robot):
    return forward_kinematics(robot, np.asarray(THESIS_START), "tcp")


def test_bundled_names():
    assert set(bundled_scenes()) == {"plane", "cylinder", "sphere", "multi",
                                     "smallcap_sphere", "smallcap_cylinder"}


def test_thesis_plane(robot, start_tcp):
    # simplan.m: normal (1, 1, 0), point = start TCP + (100, 100, 0) mm
    (surf,) = load_scene("plane", robot).surfaces
    plane = surf.primitive
    assert isinstance(plane, Plane)
    np.testing.assert_allclose(-plane.normal, np.array([1, 1, 0]) / np.sqrt(2), atol=1e-15)
    point = start_tcp[:3, 3] + np.array([0.1, 0.1, 0.0])
    np.testing.assert_allclose(plane.signed_distance([point]), 0.0, atol=1e-15)
    # the tool (along base +y) is outside the board and meets it 200 mm ahead
    assert plane.signed_distance([start_tcp[:3, 3]])[0] > 0
    hit = plane.intersect_ray([start_tcp[:3, 3]], [start_tcp[:3, 2]])[0]
    assert hit == pytest.approx(0.2)


def test_thesis_cylinder(robot, start_tcp):
    # horizontal, r = 400 mm, surface 100 mm in front of the tool (thesis 6.2)
    (surf,) = load_scene("cylinder", robot).surfaces
    cyl = surf.primitive
    assert isinstance(cyl, Cylinder) and cyl.radius == pytest.approx(0.4)
    assert abs(cyl.axis_direction[2]) < 1e-12  # horizontal
    assert abs(cyl.axis_direction @ start_tcp[:3, 2]) < 1e-12  # across the tool
    hit = cyl.intersect_ray([start_tcp[:3, 3]], [start_tcp[:3, 2]])[0]
    assert hit == pytest.approx(0.1)


def test_sphere_and_multi(robot, start_tcp):
    (ball,) = load_scene("sphere", robot).surfaces
    assert isinstance(ball.primitive, Sphere)
    assert ball.primitive.intersect_ray([start_tcp[:3, 3]], [start_tcp[:3, 2]])[0] == \
        pytest.approx(0.05)
    multi = load_scene("multi", robot)
    assert [s.kind for s in multi.surfaces] == ["plane", "plane", "cylinder"]
    # the two faces share their edge: 100 mm ahead, at the start TCP's height
    edge = start_tcp[:3, 3] + np.array([0.0, 0.1, 0.0])
    for s in multi.surfaces[:2]:
        np.testing.assert_allclose(s.primitive.signed_distance([edge]), 0.0, atol=1e-12)
        p, _, _d = s.closest([edge])
        np.testing.assert_allclose(p[0], edge, atol=1e-12)
    # every bundled scene leaves the start TCP in free air
    for name in bundled_scenes():
        assert load_scene(name, robot).signed_distance([start_tcp[:3, 3]])[0] > 0.01


def test_start_tcp_frame_follows_the_tool(robot):
    import dataclasses

    longer = dataclasses.replace(robot, tool=dataclasses.replace(robot.tool, free_length=0.3))
    a = load_scene("cylinder", robot).surfaces[0].primitive
    b = load_scene("cylinder", longer).surfaces[0].primitive
    np.testing.assert_allclose(b.axis_point - a.axis_point, [0, 0.07, 0], atol=1e-12)


def test_round_trip_dict(robot):
    for name in bundled_scenes():
        scene = load_scene(name, robot)
        back = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
        assert back.to_dict() == scene.to_dict()


def test_closest_bounds():
    wall = SceneSurface(name="w", primitive=Plane(normal=[0, 0, 1], offset=0.0),
                        bounds=RectBounds(center=(0, 0, 0), u_axis=(1, 0, 0),
                                          half_size=(0.1, 0.1)))
    p, _n, d = wall.closest([[0.05, 0, 0.01], [0.2, 0, 0.01], [0.2, 0, -0.01]])
    np.testing.assert_allclose(d[:2], [0.01, np.hypot(0.1, 0.01)])
    np.testing.assert_allclose(p[1], [0.1, 0, 0])  # the rim
    assert np.isinf(d[2])  # beyond the edge, under the board: not this surface


TOML = """
format_version = 1
name = "t"
[[surface]]
kind = "sphere"
center_mm = [0, 0, 0]
radius_mm = 100
"""


def test_stiffness_units():
    a = scene_from_toml(TOML + "stiffness_N_per_m = 2e5\n", "t.toml").surfaces[0]
    b = scene_from_toml(TOML + "stiffness_N_per_mm = 200\n", "t.toml").surfaces[0]
    assert a.stiffness == pytest.approx(2e5) and b.stiffness == pytest.approx(2e5)
    with pytest.raises(SceneFileError, match="not both"):
        scene_from_toml(TOML + "stiffness_N_per_m = 1\nstiffness_N_per_mm = 1\n", "t.toml")


def test_minimal_toml():
    scene = scene_from_toml(TOML, "t.toml")
    (s,) = scene.surfaces
    assert s.primitive.radius == pytest.approx(0.1)
    assert s.stiffness == pytest.approx(1e6) and s.friction == pytest.approx(0.1)


@pytest.mark.parametrize(("text", "message"), [
    (TOML + "colour = 'red'\n", r"t\.toml: surface\[0\]\.colour: unknown key"),
    (TOML.replace("radius_mm = 100", ""), r"t\.toml: surface\[0\]\.radius_mm: missing"),
    (TOML.replace('"sphere"', '"torus"'), r"surface\[0\]\.kind: expected 'plane', 'cylinder' "
                                          r"or 'sphere', got 'torus'"),
    (TOML.replace("radius_mm = 100", "radius_mm = 'big'"),
     r"surface\[0\]\.radius_mm: expected a number, got 'big'"),
    (TOML.replace("radius_mm = 100", "radius_mm = -1"), r"surface\[0\]: radius: expected"),
    ("[frame]\norigin = 'moon'\n", r"frame\.origin: expected 'base' or 'start_tcp'"),
    ("x = [", r"t\.toml: invalid TOML"),
    (TOML + "friction = -1\n", r"surface\[0\]: friction: expected a non-negative number"),
])
def test_toml_errors(text, message):
    with pytest.raises(SceneFileError, match=message):
        scene_from_toml(text, "t.toml")


def test_unknown_scene_name():
    with pytest.raises(SceneFileError, match=r"unknown scene 'pyramid': expected one of "
                                             r"cylinder, multi, plane, smallcap_cylinder, "
                                             r"smallcap_sphere, sphere"):
        load_scene("pyramid")


def test_unreadable_file(tmp_path):
    with pytest.raises(SceneFileError, match=r"missing\.toml: cannot read the file"):
        load_scene(tmp_path / "missing.toml")
