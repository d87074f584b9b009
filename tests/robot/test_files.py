"""Robot description files: bundled values (lab-setup.md) and validation errors."""

from __future__ import annotations

import re

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.errors import RobotFileError
from surfid.robot import bundled_robots, load_robot, robot_from_toml


def test_bundled_irb2000_values_match_lab_setup(robot):
    # lab-setup.md, DH table (mm, rad)
    assert_allclose(robot.dh.a, [0, 0.710, 0.125, 0, 0, 0], atol=1e-12)
    assert_allclose(robot.dh.d, [0.750, 0, 0, 0.850, 0, 0.100], atol=1e-12)
    assert_allclose(robot.dh.alpha, np.pi / 2 * np.array([-1, 0, -1, 1, -1, 0]), atol=1e-12)
    # theta2 = q2 - pi/2, theta3 = q3 - q2
    q = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    assert_allclose(robot.dh.thetas(q), [0.1, 0.2 - np.pi / 2, 0.1, 0.4, 0.5, 0.6], atol=1e-12)
    assert_allclose(robot.drive.gear_ratios, [120, 150, 110, 90, 80, 60])
    assert_allclose(robot.sensor.rotation_z, np.pi / 4)
    assert robot.sensor.raw_left_handed
    assert robot.sensor.raw_torque_scale == pytest.approx(0.1)  # N·dm
    assert robot.tool.spring_constant == pytest.approx(350.0)  # 0.35 N/mm
    assert robot.tool.tip_radius == pytest.approx(1e-3)
    assert robot.tool.free_length == pytest.approx(0.230)
    assert robot.payload.mass == pytest.approx(7.0)
    assert_allclose(robot.payload.cog, [0, 0, 0.139])
    assert robot.payload.gravity == pytest.approx(9.81)
    assert_allclose(robot.dynamics.time_constants, [0.1125, 0.0975, 0.07, 0.1, 0.0825, 0.11])
    assert robot.dynamics.sample_time == pytest.approx(0.005)
    assert_allclose(np.degrees(robot.limits.max_speed), 50.0)


def test_defaults_are_flagged_as_placeholders(robot):
    # values marked (default) in lab-setup.md, and the accuracy figures (in
    # neither the thesis nor the spec: surfid's documented defaults)
    assert set(robot.placeholders) == {
        "drive.gear_ratios", "sensor.offset_mm", "tool.free_length_mm", "tool.tip_radius_mm",
        "accuracy.flatness_mm", "accuracy.flatness_relative",
    }
    assert "irb2000" in bundled_robots()


def test_limits_include_q2_plus_q3(robot):
    d = np.radians
    assert robot.limits.within(d([0, 30, 25, 0, 0, 0]))
    assert not robot.limits.within(d([0, 30, 31, 0, 0, 0]))  # q2 + q3 = 61 deg
    assert not robot.limits.within(d([151, 0, 0, 0, 0, 0]))
    assert not robot.limits.within(d([0, 0, 0, 0, 0, 201]))
    names = robot.limits.names()
    viol = robot.limits.violations(d([0, 30, 31, 0, 0, 0]))
    assert [n for n, v in zip(names, viol, strict=True) if v] == ["q2+q3"]


def _text(robot) -> str:
    return robot.toml_text


@pytest.mark.parametrize(
    ("old", "new", "key", "expected"),
    [
        ("gear_ratios = [120.0, 150.0, 110.0, 90.0, 80.0, 60.0]",
         "gear_ratios = [120.0, 150.0]", "drive.gear_ratios", "a list of 6 finite numbers"),
        ("rotation_z_deg = 45.0", 'rotation_z_deg = "ninety"', "sensor.rotation_z_deg",
         "a number"),
        ('raw_torque_unit = "N*dm"', 'raw_torque_unit = "lbf*in"', "sensor.raw_torque_unit",
         "one of"),
        ("spring_constant_N_per_mm = 0.35", "spring_constant_N_per_mm = -1",
         "tool.spring_constant_N_per_mm", "a positive number"),
        ("mass_kg = 7.0", "", "payload.mass_kg", "a value"),
        ("flatness_mm = 1.0", "flatness_mm = -0.5", "accuracy.flatness_mm",
         "a finite number >= 0"),
        ("flatness_relative = 0.002", "flatness_relative = 2", "accuracy.flatness_relative",
         "a number in [0, 1)"),
        ("# max_radius_mm = 10000.0", "max_radius_mm = 0", "accuracy.max_radius_mm",
         "a positive number"),
    ],
)
def test_errors_name_file_key_and_expectation(robot, old, new, key, expected):
    text = _text(robot)
    assert old in text
    pattern = re.escape(f"cell.toml: {key}") + ".*" + re.escape(expected)
    with pytest.raises(RobotFileError, match=pattern):
        robot_from_toml(text.replace(old, new), "cell.toml")


def test_not_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("this is = = not toml")
    with pytest.raises(RobotFileError, match=r"bad\.toml: not valid TOML"):
        load_robot(bad)
    with pytest.raises(RobotFileError, match=r"nope\.toml: no such file.*bundled: irb2000"):
        load_robot(tmp_path / "nope.toml")


def test_load_from_path_equals_bundled(robot, tmp_path):
    p = tmp_path / "cell.toml"
    p.write_text(robot.toml_text)
    other = load_robot(p)
    assert other.source == str(p)
    assert_allclose(other.drive.joint_from_motor, robot.drive.joint_from_motor)


def test_models_are_frozen(robot):
    with pytest.raises(AttributeError):
        robot.name = "x"  # type: ignore[misc]
    with pytest.raises(ValueError):
        robot.dh.a[0] = 1.0


def test_accuracy_table_is_parsed_into_si_with_defaults(robot):
    assert robot.accuracy.flatness == pytest.approx(1e-3)
    assert robot.accuracy.flatness_relative == pytest.approx(0.002)
    assert robot.accuracy.max_radius == float("inf")
    text = _text(robot).replace("# max_radius_mm = 10000.0", "max_radius_mm = 5000.0")
    text = text.replace("flatness_mm = 1.0", "flatness_mm = 0.25")
    other = robot_from_toml(text, "cell.toml")
    assert other.accuracy.flatness == pytest.approx(0.25e-3)
    assert other.accuracy.max_radius == pytest.approx(5.0)
    # a file without [accuracy] gets the documented defaults
    start = text.index("[accuracy]")
    bare = text[:start].replace('    "accuracy.flatness_mm",\n', "").replace(
        '    "accuracy.flatness_relative",\n', "")
    plain = robot_from_toml(bare, "cell.toml")
    assert (plain.accuracy.flatness, plain.accuracy.flatness_relative) == (1e-3, 0.002)
