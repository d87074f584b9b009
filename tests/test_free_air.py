"""The free-air detector (surfid.wrench.free_air): one implementation for the
pipeline and the bias-drift estimate."""

from __future__ import annotations

import numpy as np
import pytest

from surfid.robot.poses import RunPoses
from surfid.wrench import bias
from surfid.wrench.filtering import dilate_mask
from surfid.wrench.free_air import DILATE_TOL, free_air, free_air_mask, near_contact


def test_bias_uses_the_one_detector():
    assert bias.free_air_mask is free_air_mask


@pytest.mark.parametrize("margin", [0.0, 0.005, 0.2, 0.3])
def test_near_contact_with_the_tolerance_is_dilate_mask(margin):
    # dilate_mask (filtering) is the reference, on a grid where t - margin
    # falls on other samples (the tolerance decides there)
    rng = np.random.default_rng(4)
    t = np.arange(2000) * 0.005
    state = rng.random(2000) < 0.01
    assert np.array_equal(near_contact(t, state, margin, tol=DILATE_TOL),
                          dilate_mask(t, state, margin))


def test_free_air_leaves_out_contacts_and_their_margin(robot):
    # 10 s at 100 Hz, one contact from 4 s to 6 s; the tool raised far off
    # the surface (the resting test does not apply): free air is every valid
    # sample more than 0.3 s from the contact
    t = np.arange(1000) * 0.01
    q = np.tile(np.radians([0, 0, 0, 90, 90, 0]), (1000, 1))
    q[:, 1] = np.where((t >= 4.0) & (t < 6.0), 0.0, np.radians(-20))  # lifted between
    valid = np.ones(1000, bool)
    valid[50] = False
    force = np.where((t >= 4.0) & (t < 6.0), 4.0, 0.0)
    poses = RunPoses.from_joints(robot, q, valid)
    free = free_air(t, force, poses, enter_force=2.0, exit_force=1.0,
                    spring_constant=robot.tool.spring_constant)
    expected = valid & ((t < 4.0 - 0.3 - 1e-9) | (t > 5.99 + 0.3 + 1e-9))
    assert np.array_equal(free, expected)


def test_free_air_keeps_out_a_pen_still_resting(robot):
    # the same contact, but the tool does not move between: after lift-off
    # (force below the exit threshold) the unloaded ball is still within the
    # compression of the surface, so no sample counts as free air
    t = np.arange(1000) * 0.01
    q = np.tile(np.radians([0, 0, 0, 90, 90, 0]), (1000, 1))
    force = np.where((t >= 4.0) & (t < 6.0), 4.0, 0.0)
    poses = RunPoses.from_joints(robot, q)
    free = free_air(t, force, poses, enter_force=2.0, exit_force=1.0,
                    spring_constant=robot.tool.spring_constant)
    assert not free.any()
