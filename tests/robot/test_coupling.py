"""Motor radians <-> joint angles (thesis 5.2; lab-logs.md example row)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose

from surfid.robot import joints_from_motors, load_robot, motors_from_joints

ROBOT = load_robot("irb2000")
motor_arrays = arrays(np.float64, (5, 6), elements=st.floats(-1e3, 1e3))


def test_spec_example_row_is_thesis_start_pose(robot):
    # lab-logs.md: m4 = 90*pi/2, m5 = 80*pi/2, m6 = -m5 -> q = (0,0,0,90,90,0) deg
    q = joints_from_motors(robot, [0.0, 0.0, 0.0, 141.3717, 125.6637, -125.6637])
    assert_allclose(np.degrees(q), [0, 0, 0, 90, 90, 0], atol=1e-4)


def test_thesis_formula_in_degrees(robot, rng):
    # thesis 5.2: deg = 180/pi/N * rad_motor; joint 6 adds motor 5
    m = rng.uniform(-100, 100, (50, 6))
    n = np.array([120, 150, 110, 90, 80, 60.0])
    expected = 180 / np.pi / n * m
    expected[:, 5] = 180 / np.pi / n[5] * (m[:, 5] + m[:, 4])
    assert_allclose(np.degrees(joints_from_motors(robot, m)), expected, rtol=1e-12)


@given(motor_arrays)
def test_round_trip(m):
    assert_allclose(motors_from_joints(ROBOT, joints_from_motors(ROBOT, m)), m, atol=1e-9)


def test_shapes(robot):
    assert joints_from_motors(robot, np.zeros(6)).shape == (6,)
    assert joints_from_motors(robot, np.zeros((2, 3, 6))).shape == (2, 3, 6)
    try:
        joints_from_motors(robot, np.zeros((4, 5)))
    except ValueError as err:
        assert "motors: expected shape (..., 6), got (4, 5)" in str(err)
    else:  # pragma: no cover
        raise AssertionError("no error")
