"""Gravity compensation against hand-derived gravity and r x F; the thesis' gravcomp."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose

from surfid.robot import load_robot
from surfid.robot.model import Payload
from surfid.wrench.gravity import (
    compensate_gravity,
    contact_wrench_at_tip,
    contact_wrench_in_base,
    gravcomp_thesis,
    gravity_in_sensor,
    gravity_wrench,
    raw_from_wrench,
    reset_wrench,
    tip_compression,
    wrench_from_raw,
)
from tests.robot.reference import irb2000_sensor

ROBOT = load_robot("irb2000")
M, G, L = 7.0, 9.81, 0.139  # lab-setup.md: 7.0 kg, g = 9.81, COG 139 mm out on z_S
S2 = math.sqrt(0.5)
D = math.pi / 180

joints = arrays(np.float64, 6, elements=st.floats(-3, 3))
wrench6 = arrays(np.float64, 6, elements=st.floats(-50, 50))


def hand_q5_sweep(alpha):
    """Gravity wrench in S on the thesis' q5 sweep (q5 = alpha, other joints 0).

    Worked out from the DH table of lab-setup.md: frame 4 at q = 0 has
    x4 = z0, y4 = x0, z4 = y0. Joint 5 turns about z4 = y0, then
    Rx(-90°) gives x6 = cos(a) z0 + sin(a) x0, y6 = -y0,
    z6 = cos(a) x0 - sin(a) z0. S is frame 6 turned +45° about z6:
    x_S = (x6 + y6)/sqrt2, y_S = (-x6 + y6)/sqrt2. Gravity is -g z0, so in S
    g_S = g (-cos(a)/sqrt2, cos(a)/sqrt2, sin(a)), and with the COG at
    (0, 0, L) the moment is r x F = (-L Fy, L Fx, 0).
    """
    f = M * G * np.array([-math.cos(alpha) * S2, math.cos(alpha) * S2, math.sin(alpha)])
    m = np.array([-L * f[1], L * f[0], 0.0])
    return np.concatenate([f, m])


def test_gravity_direction_at_reset_pose_points_along_plus_z():
    # lab-setup.md: at q = (0,0,0,0,90°,0) z_S points straight down, so gravity
    # acts along +z_S and the COG (on z_S) gives no moment.
    q = np.array([0, 0, 0, 0, 90 * D, 0])
    assert_allclose(gravity_in_sensor(ROBOT, q), [0, 0, G], atol=1e-12)
    assert_allclose(gravity_wrench(ROBOT, q), [0, 0, M * G, 0, 0, 0], atol=1e-12)
    assert_allclose(reset_wrench(ROBOT), [0, 0, M * G, 0, 0, 0], atol=1e-12)


def test_gravity_wrench_at_home_pose_by_hand():
    # q = 0: the tool points along base +x; x_S = (-y0 + z0)/sqrt2, y_S = (-z0 - y0)/sqrt2
    # so g_S = g (-1/sqrt2, +1/sqrt2, 0); moment r x F with r = (0, 0, L).
    f = M * G * np.array([-S2, S2, 0.0])
    m = np.array([0 * f[2] - L * f[1], L * f[0] - 0 * f[2], 0.0])
    assert_allclose(gravity_wrench(ROBOT, np.zeros(6)), np.r_[f, m], atol=1e-12)


@pytest.mark.parametrize("alpha_deg", [-90, -60, -30, 0, 10, 45, 80, 90])
def test_gravity_wrench_on_the_q5_sweep_by_hand(alpha_deg):
    q = np.array([0, 0, 0, 0, alpha_deg * D, 0])
    assert_allclose(gravity_wrench(ROBOT, q), hand_q5_sweep(alpha_deg * D), atol=1e-12)


def test_thesis_equations_5_and_6_hold_on_reset_zeroed_readings():
    # eq. 5: sqrt(fx² + fy²) = m g cos(a); eq. 6: fz + m g = m g sin(a)
    for a in np.arange(-90, 91, 10) * D:
        w = gravity_wrench(ROBOT, [0, 0, 0, 0, a, 0]) - reset_wrench(ROBOT)
        assert math.hypot(w[0], w[1]) == pytest.approx(M * G * math.cos(a), abs=1e-9)
        assert w[2] + M * G == pytest.approx(M * G * math.sin(a), abs=1e-9)


def test_vectorised_over_samples_and_matches_reference_kinematics(rng):
    q = rng.uniform(-2, 2, (50, 6))
    got = gravity_wrench(ROBOT, q)
    assert got.shape == (50, 6)
    for qi, wi in zip(q, got, strict=True):
        r = irb2000_sensor(qi)[:3, :3]  # independent FK (tests/robot/reference.py)
        f = M * r.T @ np.array([0, 0, -G])
        m = np.array([-L * f[1], L * f[0], 0.0])  # (0,0,L) x F written out
        assert_allclose(wi, np.r_[f, m], atol=1e-10)


@given(joints)
def test_free_air_compensates_to_zero_in_any_pose(q):
    measured = gravity_wrench(ROBOT, q) - reset_wrench(ROBOT)
    assert_allclose(compensate_gravity(ROBOT, q, measured), 0.0, atol=1e-10)


@given(joints)
def test_gravity_force_has_magnitude_mg_and_moment_is_perpendicular(q):
    w = gravity_wrench(ROBOT, q)
    assert np.linalg.norm(w[:3]) == pytest.approx(M * G)
    assert abs(w[:3] @ w[3:]) < 1e-9


@given(joints, wrench6)
def test_known_contact_is_recovered_with_offset(q, contact):
    offset = np.array([0.3, -0.2, 0.5, 0.01, 0.02, -0.01])
    measured = gravity_wrench(ROBOT, q) + contact - reset_wrench(ROBOT) + offset
    assert_allclose(compensate_gravity(ROBOT, q, measured, offset=offset), contact, atol=1e-9)


def test_other_payload_is_used():
    p = Payload(mass=2.0, cog=[0.01, 0.0, 0.05], gravity=9.81)
    q = np.zeros(6)
    f = 2.0 * G * np.array([-S2, S2, 0.0])
    m = np.cross([0.01, 0.0, 0.05], f)
    assert_allclose(gravity_wrench(ROBOT, q, p), np.r_[f, m], atol=1e-12)


def test_contact_at_tip_has_no_moment_about_the_tip():
    q = np.array([0.1, 0.2, -0.1, 0.5, 1.0, 0.3])
    f = np.array([0.4, -0.7, -4.0])  # pushes back along the tool: negative fz
    k = ROBOT.tool.spring_constant
    tip = np.array([0, 0, ROBOT.tool.free_length - 4.0 / k])  # spring compressed 4 N / k
    contact_s = np.r_[f, np.cross(tip, f)]
    measured = gravity_wrench(ROBOT, q) + contact_s - reset_wrench(ROBOT)
    assert tip_compression(ROBOT, contact_s) == pytest.approx(4.0 / k)
    assert_allclose(contact_wrench_at_tip(ROBOT, q, measured), np.r_[f, 0, 0, 0], atol=1e-9)


def test_contact_in_base_axes_about_each_point():
    q = np.array([0.1, 0.2, -0.1, 0.5, 1.0, 0.3])
    s2b = irb2000_sensor(q)
    r, p = s2b[:3, :3], s2b[:3, 3]
    f_s = np.array([0.4, -0.7, -4.0])
    tip = np.array([0, 0, ROBOT.tool.free_length])
    contact_s = np.r_[f_s, np.cross(tip, f_s)]
    measured = gravity_wrench(ROBOT, q) + contact_s - reset_wrench(ROBOT)
    f_b = r @ f_s
    got = contact_wrench_in_base(ROBOT, q, measured, about="tcp", compression=0.0)
    assert_allclose(got, np.r_[f_b, 0, 0, 0], atol=1e-9)
    got = contact_wrench_in_base(ROBOT, q, measured, about="sensor")
    assert_allclose(got, np.r_[f_b, r @ np.cross(tip, f_s)], atol=1e-9)
    got = contact_wrench_in_base(ROBOT, q, measured, about="base")
    tip_b = p + r @ tip  # the force acts at the tip: moment about base origin = r x F
    assert_allclose(got, np.r_[f_b, np.cross(tip_b, f_b)], atol=1e-9)
    with pytest.raises(ValueError, match="about: expected 'base', 'sensor' or 'tcp'"):
        contact_wrench_in_base(ROBOT, q, measured, about="flange")


def test_raw_conversion_negates_y_and_scales_ndm():
    raw = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])  # N, N·dm, left-handed
    s = wrench_from_raw(ROBOT, raw)
    assert_allclose(s, [1, -2, 3, 0.4, -0.5, 0.6])
    assert_allclose(raw_from_wrench(ROBOT, s), raw)


def test_thesis_gravcomp_agrees_with_compensate_gravity_on_the_thesis_case(rng):
    # The thesis cell: reset at q5 = 90°, m g = 7.0 * 9.81, COG 139 mm on z_S.
    q = np.zeros((19, 6))
    q[:, 4] = np.arange(-90, 91, 10) * D
    q[:, 3] = rng.uniform(-0.3, 0.3, 19)  # some wrist roll too
    contact_s = np.c_[rng.normal(0, 2, (19, 3)), rng.normal(0, 0.1, (19, 3))]
    measured_s = gravity_wrench(ROBOT, q) + contact_s - reset_wrench(ROBOT)
    raw = raw_from_wrench(ROBOT, measured_s)  # left-handed, N·dm, as logged
    ours = raw_from_wrench(ROBOT, compensate_gravity(ROBOT, q, measured_s))
    thesis = gravcomp_thesis(ROBOT, q, raw, mg=M * G)
    assert_allclose(thesis, ours, atol=1e-9)
    assert_allclose(wrench_from_raw(ROBOT, thesis), contact_s, atol=1e-9)
    # one sample at a time gives the same
    assert_allclose(gravcomp_thesis(ROBOT, q[3], raw[3], mg=M * G), thesis[3], atol=1e-12)


def test_thesis_gravcomp_default_weight_is_70_newton():
    q = np.array([0, 0, 0, 0, 90 * D, 0])
    # at the reset pose the zeroed reading is 0 and stays 0 whatever mg
    assert_allclose(gravcomp_thesis(ROBOT, q, np.zeros(6)), 0.0, atol=1e-9)
    q0 = np.zeros(6)
    raw = raw_from_wrench(ROBOT, gravity_wrench(ROBOT, q0) - reset_wrench(ROBOT))
    out = gravcomp_thesis(ROBOT, q0, raw)  # mg = 70 N instead of 68.67 N
    assert out[2] == pytest.approx(70.0 - M * G, abs=1e-9)


def test_bad_shapes_name_the_parameter():
    with pytest.raises(ValueError, match=r"wrench_s: expected shape \(\.\.\., 6\)"):
        compensate_gravity(ROBOT, np.zeros(6), np.zeros(5))
    with pytest.raises(ValueError, match=r"q: expected shape \(\.\.\., 6\)"):
        gravity_wrench(ROBOT, np.zeros(7))
