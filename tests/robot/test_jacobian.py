"""Wrench transform (thesis eq. 4) against moment = r x F, and the Jacobian."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose

from surfid.robot import (
    force_jacobian,
    forward_kinematics,
    geometric_jacobian,
    load_robot,
    transform_wrench,
    wrench_transform_matrix,
)

ROBOT = load_robot("irb2000")
vec6 = arrays(np.float64, 6, elements=st.floats(-10, 10))
joints = arrays(np.float64, 6, elements=st.floats(-3, 3))


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_against_r_cross_f_by_hand():
    # Frame A sits at p = (0.1, 0.2, 0.3) in B, rotated 90 deg about z.
    a2b = np.eye(4)
    a2b[:3, :3] = _rot([0, 0, 1], np.pi / 2)
    a2b[:3, 3] = [0.1, 0.2, 0.3]
    # A force of 2 N along x_A (= +y_B) acting at A's origin, no moment in A.
    w_b = transform_wrench([2, 0, 0, 0, 0, 0], a2b)
    f_b = np.array([0, 2.0, 0])
    m_b = np.cross([0.1, 0.2, 0.3], f_b)  # r x F, worked out: (-0.6, 0, 0.2)
    assert_allclose(m_b, [-0.6, 0, 0.2])
    assert_allclose(w_b, np.r_[f_b, m_b], atol=1e-15)


@given(vec6, joints, arrays(np.float64, 3, elements=st.floats(-0.5, 0.5)))
def test_point_force_moment_about_base(f_and_unused, q, r_s):
    # A pure force F applied at point r (in S) gives, about S's origin, M_S = r x F.
    # About the base origin the moment must be x_base x F_base where x_base is the
    # point of application in base coordinates -- derived without eq. 4.
    f_s = f_and_unused[:3]
    w_s = np.r_[f_s, np.cross(r_s, f_s)]
    s2b = forward_kinematics(ROBOT, q, "sensor")
    r, p = s2b[:3, :3], s2b[:3, 3]
    x_base = p + r @ r_s
    expected = np.r_[r @ f_s, np.cross(x_base, r @ f_s)]
    assert_allclose(transform_wrench(w_s, s2b), expected, atol=1e-9)
    assert_allclose(force_jacobian(ROBOT, q) @ w_s, expected, atol=1e-9)


@given(vec6, vec6, joints)
def test_power_invariance(w_a, twist_b_seed, q):
    # power w . v is frame independent: v_A = Ad(b2a) v_B, w_B = Ad(b2a)^T w_A
    a2b = forward_kinematics(ROBOT, q, "tcp")
    w_b = transform_wrench(w_a, a2b)
    # twist of frame B expressed in B ([v; w]); transform to A with the motion adjoint
    b2a = np.linalg.inv(a2b)
    r, p = b2a[:3, :3], b2a[:3, 3]
    v_b, om_b = twist_b_seed[:3], twist_b_seed[3:]
    om_a = r @ om_b
    v_a = r @ v_b + np.cross(p, om_a)
    assert np.isclose(w_b @ twist_b_seed, w_a @ np.r_[v_a, om_a], atol=1e-7)


def test_composition():
    rng = np.random.default_rng(3)
    q1, q2 = rng.uniform(-1, 1, (2, 6))
    t1 = forward_kinematics(ROBOT, q1)
    t2 = forward_kinematics(ROBOT, q2)
    assert_allclose(wrench_transform_matrix(t1 @ t2),
                    wrench_transform_matrix(t1) @ wrench_transform_matrix(t2), atol=1e-12)
    assert_allclose(wrench_transform_matrix(np.linalg.inv(t1)),
                    np.linalg.inv(wrench_transform_matrix(t1)), atol=1e-10)


def test_geometric_jacobian_by_finite_differences():
    rng = np.random.default_rng(4)
    for q in rng.uniform(-1.5, 1.5, (10, 6)):
        j = geometric_jacobian(ROBOT, q, "tcp")
        eps = 1e-6
        for k in range(6):
            dq = np.zeros(6)
            dq[k] = eps
            t0 = forward_kinematics(ROBOT, q - dq, "tcp")
            t1 = forward_kinematics(ROBOT, q + dq, "tcp")
            v = (t1[:3, 3] - t0[:3, 3]) / (2 * eps)
            dr = t1[:3, :3] @ t0[:3, :3].T
            w = np.array([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0],
                          dr[1, 0] - dr[0, 1]]) / (4 * eps)
            assert_allclose(j[:3, k], v, atol=1e-6)
            assert_allclose(j[3:, k], w, atol=1e-6)
