"""Inverse kinematics: FK∘IK round trips in every configuration, limits, errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from surfid.errors import JointLimitError, UnreachablePoseError
from surfid.robot import (
    CONFIGS,
    Config,
    forward_kinematics,
    frame2flange,
    inverse_kinematics,
    load_robot,
    solve_ik,
)

from .reference import irb2000_flange

ROBOT = load_robot("irb2000")
# joint vectors away from the wrist singularity (|sin q5| > 0.05) and the
# elbow/shoulder singularities; q3 relative to ground as the robot defines it
joint_vectors = st.tuples(
    st.floats(-2.5, 2.5), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
    st.floats(-3.0, 3.0), st.floats(0.05, 3.09).map(lambda x: x * 1.0),
    st.floats(-3.0, 3.0),
).map(np.array)


def _angle_close(a, b, atol):
    d = (np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi
    return np.all(np.abs(d) < atol)


@given(joint_vectors, st.sampled_from(["flange", "sensor", "tcp"]))
def test_fk_ik_round_trip_every_configuration(q, frame):
    target = forward_kinematics(ROBOT, q, frame)
    res = inverse_kinematics(ROBOT, target, frame)
    # the generating joints are one of the solutions
    assert any(_angle_close(res.q[k], q, 1e-7) for k in range(8) if res.reachable[k])
    # every reachable configuration reproduces the pose (independent FK)
    n_ok = 0
    f2f = frame2flange(ROBOT, frame)
    for k in range(len(CONFIGS)):
        if not res.reachable[k]:
            continue
        n_ok += 1
        assert_allclose(irb2000_flange(res.q[k]) @ f2f, target, atol=1e-8)
    assert n_ok >= 2


@given(joint_vectors)
def test_nearest_to_seed_recovers_joints(q):
    res = inverse_kinematics(ROBOT, forward_kinematics(ROBOT, q), seed=q)
    qq, ok, _ = res.select(seed=q, require_limits=False)
    assert ok
    assert_allclose(qq, q, atol=1e-7)


def test_every_configuration_is_distinct_and_labelled():
    q = np.radians([20, 10, 15, 30, 60, -40])
    res = inverse_kinematics(ROBOT, forward_kinematics(ROBOT, q))
    assert res.reachable.all()
    sols = res.q
    for i in range(8):
        for j in range(i + 1, 8):
            assert not _angle_close(sols[i], sols[j], 1e-6)
    labels = {c.label() for c in CONFIGS}
    assert len(labels) == 8
    assert Config.parse("up/front/noflip") == Config(1, 1, 1)
    with pytest.raises(ValueError, match="unknown word 'sideways'"):
        Config.parse("front/sideways/flip")


def test_batch_shapes_and_unreachable():
    q = np.radians([[0, 0, 0, 90, 90, 0], [10, 5, 5, 20, 40, 10]])
    targets = forward_kinematics(ROBOT, q)
    far = targets[0].copy()
    far[:3, 3] = [5.0, 0, 0]
    res = inverse_kinematics(ROBOT, np.stack([targets[0], targets[1], far]))
    assert res.q.shape == (3, 8, 6)
    assert res.reachable[:2].any(axis=1).all()
    assert not res.reachable[2].any()
    assert np.isnan(res.q[2]).all()


def test_solve_ik_errors_name_pose_and_joint():
    far = np.eye(4)
    far[:3, 3] = [5.0, 0, 0]
    with pytest.raises(UnreachablePoseError, match=r"\(5000\.0, 0\.0, 0\.0\) mm is outside"):
        solve_ik(ROBOT, far)
    # q2 + q3 = 80 deg: reachable but only outside the linear limit in this config
    q = np.radians([0, 40, 40, 0, 45, 0])
    with pytest.raises(JointLimitError, match=r"q2\+q3"):
        solve_ik(ROBOT, forward_kinematics(ROBOT, q), config=Config(1, 1, 1))


def test_limits_reported_per_solution():
    q = np.radians([0, 0, 0, 90, 90, 0])
    res = inverse_kinematics(ROBOT, forward_kinematics(ROBOT, q, "sensor"), "sensor")
    qq = solve_ik(ROBOT, forward_kinematics(ROBOT, q, "sensor"), "sensor")
    assert_allclose(qq, q, atol=1e-9)
    assert res.within_limits.sum() >= 1
    assert (res.within_limits <= res.reachable).all()
