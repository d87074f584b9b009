"""Forward kinematics against the spec's reference poses and an independent reference."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.robot import forward_kinematics, joints_from_motors

from .reference import dh_matrix, irb2000_flange, irb2000_sensor

D = np.radians


def test_reference_pose_flange_at_zero(robot):
    # lab-setup.md Checks: at q = 0 the flange is at (950, 0, 1585) mm
    t = forward_kinematics(robot, np.zeros(6))
    assert_allclose(t[:3, 3], [0.950, 0.0, 1.585], atol=1e-12)


def test_reference_pose_sensor_z_down(robot):
    # lab-setup.md Checks: at q = (0,0,0,0,90,0) z_S points straight down
    t = forward_kinematics(robot, D([0, 0, 0, 0, 90, 0]), "sensor")
    assert_allclose(t[:3, 2], [0, 0, -1], atol=1e-12)


def test_reference_pose_thesis_start(robot):
    # lab-setup.md Checks: at q = (0,0,0,90,90,0) S is at (850, 100, 1585) mm, z_S along +y
    t = forward_kinematics(robot, D([0, 0, 0, 90, 90, 0]), "sensor")
    assert_allclose(t[:3, 3], [0.850, 0.100, 1.585], atol=1e-12)
    assert_allclose(t[:3, 2], [0, 1, 0], atol=1e-12)


def test_thesis_T01_listing(robot):
    # Appendix A.1: T01(j1) = [cos -> 0 -sin 0; sin 0 cos 0; 0 -1 0 750; 0 0 0 1] (mm)
    from surfid.robot import link_transforms

    j1 = 0.3
    expected = np.array([[np.cos(j1), 0, -np.sin(j1), 0], [np.sin(j1), 0, np.cos(j1), 0],
                         [0, -1, 0, 0.750], [0, 0, 0, 1]])
    assert_allclose(link_transforms(robot, [j1, 0, 0, 0, 0, 0])[0], expected, atol=1e-12)


def test_matches_independent_reference(robot, rng):
    q = rng.uniform(-np.pi, np.pi, (200, 6))
    fl = forward_kinematics(robot, q)
    se = forward_kinematics(robot, q, "sensor")
    for i in range(len(q)):
        assert_allclose(fl[i], irb2000_flange(q[i]), atol=1e-12)
        assert_allclose(se[i], irb2000_sensor(q[i]), atol=1e-12)


def test_tcp_with_compression(robot, rng):
    # tip-ball centre on z_S at free length minus compression (lab-setup.md, Tool)
    q = rng.uniform(-1, 1, (20, 6))
    c = rng.uniform(0, 0.02, 20)
    tcp = forward_kinematics(robot, q, "tcp", compression=c)
    for i in range(20):
        s = irb2000_sensor(q[i])
        expected = s @ dh_matrix(0, 0, robot.tool.free_length - c[i], 0)
        assert_allclose(tcp[i], expected, atol=1e-12)
    # 4 N on a 0.35 N/mm spring compresses 11.4 mm
    assert 4.0 / robot.tool.spring_constant == pytest.approx(0.011428, rel=1e-3)


def test_spec_example_row_to_pose(robot):
    # lab-logs.md example row -> thesis start pose -> S at (850, 100, 1585) mm
    q = joints_from_motors(robot, [0.0, 0.0, 0.0, 141.3717, 125.6637, -125.6637])
    t = forward_kinematics(robot, q, "sensor")
    assert_allclose(t[:3, 3], [0.850, 0.100, 1.585], atol=1e-5)


def test_vectorised_shapes(robot):
    assert forward_kinematics(robot, np.zeros(6)).shape == (4, 4)
    assert forward_kinematics(robot, np.zeros((3, 6))).shape == (3, 4, 4)
    assert forward_kinematics(robot, np.zeros((2, 5, 6)), "tcp").shape == (2, 5, 4, 4)
    with pytest.raises(ValueError, match=r"frame: expected one of flange, sensor, tcp"):
        forward_kinematics(robot, np.zeros(6), "elbow")  # type: ignore[arg-type]
