"""The scalar kinematics, the trajectories and the controller's rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from surfid.robot import CONFIGS, forward_kinematics, inverse_kinematics
from surfid.sim.controller import ControllerParams, ForceController, ScalarArm
from surfid.sim.trajectory import (
    THESIS_START,
    TrajectoryFileError,
    circle_trajectory,
    hold_trajectory,
    joint_trajectory,
    load_waypoints,
    raster_trajectory,
)

joint_vectors = st.lists(st.floats(-2.5, 2.5), min_size=6, max_size=6)


@pytest.fixture(scope="module")
def arm(robot):
    return ScalarArm(robot)


def _columns(pose):
    x, y, z, o = pose
    return np.column_stack([x, y, z]), np.asarray(o)


@given(q=joint_vectors)
def test_scalar_fk_matches_vectorised(robot, q):
    arm = ScalarArm(robot)
    for frame, fn in (("sensor", arm.sensor_pose), ("tcp", arm.tcp_pose),
                      ("flange", arm.flange_pose)):
        rot, o = _columns(fn(q))
        ref = forward_kinematics(robot, np.asarray(q), frame)
        np.testing.assert_allclose(rot, ref[:3, :3], atol=1e-12)
        np.testing.assert_allclose(o, ref[:3, 3], atol=1e-12)


def test_scalar_tcp_compression(robot, arm):
    _, o = _columns(arm.tcp_pose(THESIS_START, 0.0114))
    ref = forward_kinematics(robot, np.asarray(THESIS_START), "tcp", compression=0.0114)
    np.testing.assert_allclose(o, ref[:3, 3], atol=1e-12)


@given(q=joint_vectors)
def test_scalar_ik_matches_vectorised(robot, q):
    arm = ScalarArm(robot)
    q = np.asarray(q)
    target = forward_kinematics(robot, q, "tcp")
    res = inverse_kinematics(robot, target, "tcp", seed=q)
    cols = tuple(tuple(target[:3, j]) for j in range(4))
    for k, cfg in enumerate(CONFIGS):
        got = arm.ik_tcp(*cols, seed=q.tolist(), config=(cfg.shoulder, cfg.elbow, cfg.wrist))
        if not res.reachable[k]:
            continue
        assert got is not None
        # same pose back (joint values may differ by the wrap convention)
        rot, o = _columns(arm.tcp_pose(got))
        np.testing.assert_allclose(o, target[:3, 3], atol=1e-9)
        np.testing.assert_allclose(rot, target[:3, :3], atol=1e-9)


def test_scalar_ik_returns_seed_branch(robot, arm):
    q0 = list(THESIS_START)
    cfg = arm.config_of(robot, q0)
    cols = arm.tcp_pose(q0)
    got = arm.ik_tcp(*cols, seed=q0, config=cfg)
    np.testing.assert_allclose(got, q0, atol=1e-12)


def test_scalar_ik_unreachable(robot, arm):
    x, y, z, _ = arm.tcp_pose(THESIS_START)
    assert arm.ik_tcp(x, y, z, (5.0, 0.0, 1.0), seed=list(THESIS_START),
                      config=arm.config_of(robot, THESIS_START)) is None


def test_circle_trajectory_geometry(robot):
    # thesis 6.2: radius 150 mm from the start pose in 80 s
    traj = circle_trajectory(robot)
    p = traj.tcp2base[:, :3, 3]
    start = forward_kinematics(robot, np.asarray(THESIS_START), "tcp")
    np.testing.assert_allclose(p[0], start[:3, 3], atol=1e-12)
    np.testing.assert_allclose(p[-1], start[:3, 3], atol=1e-9)
    center = np.asarray(traj.meta["center"])
    np.testing.assert_allclose(np.linalg.norm(p - center, axis=1), 0.150, atol=1e-12)
    # in the plane perpendicular to the start tool axis (base +y)
    np.testing.assert_allclose((p - p[0]) @ start[:3, 2], 0.0, atol=1e-12)
    assert traj.duration == pytest.approx(80.0)
    assert circle_trajectory(robot, speed=2.0).duration == pytest.approx(40.0)
    assert traj.force_control.all() and not traj.wait.any()


def test_raster_trajectory_structure(robot):
    traj = raster_trajectory(robot, n_lines=3, line_length=0.05, spacing=0.02, lift=0.01)
    assert traj.overlay == "tool"
    # three waits for contact, one per line, and force control off while lifting
    assert traj.wait.sum() == 3
    assert (~traj.force_control).any()
    p = traj.tcp2base[:, :3, 3]
    z0 = traj.tcp2base[0, :3, 2]
    depth = (p - p[0]) @ z0
    assert depth.min() == pytest.approx(-0.03)  # three lift-offs of 10 mm, the last one final
    # the session ends in free air: lifted, force control off, for final_pause
    n_end = round(1.0 / traj.h)
    assert not traj.force_control[-n_end:].any()
    np.testing.assert_allclose(depth[-n_end:], -0.03, atol=1e-12)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / traj.h
    assert speed[traj.force_control[1:]].max() == pytest.approx(0.010, rel=1e-6)


def test_raster_line_directions(robot):
    # across and then down: each line starts where the transfer ends
    traj = raster_trajectory(robot, start_offset=(0, 0, 0), lines=[0.0, 0.05],
                             line_directions=[(1, 0, 0), (0, 0, -1)], line_length=[0.04, 0.04],
                             step_direction=(1, 0, 0), lift=0.03, final_pause=0.0)
    p = traj.tcp2base[:, :3, 3] - traj.tcp2base[0, :3, 3]
    on = traj.force_control
    first, second = np.flatnonzero(on[: len(on) // 2]), np.flatnonzero(on[len(on) // 2:])
    np.testing.assert_allclose(p[first[-1]], [0.04, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(p[-1] - p[len(on) // 2 + second[0]], [0.0, 0.0, -0.04],
                               atol=1e-12)
    with pytest.raises(ValueError, match=r"line_directions: expected shape \(2, 3\)"):
        raster_trajectory(robot, lines=[0.0, 0.05], line_directions=[(1, 0, 0)])
    # one length per line
    short = raster_trajectory(robot, start_offset=(0, 0, 0), lines=[0.0, 0.05],
                              line_directions=[(1, 0, 0), (0, 0, -1)],
                              line_length=[0.04, 0.02], step_direction=(1, 0, 0), lift=0.03,
                              final_pause=0.0)
    p = short.tcp2base[:, :3, 3] - short.tcp2base[0, :3, 3]
    np.testing.assert_allclose(p[-1] - p[len(short.force_control) // 2
                                         + np.flatnonzero(short.force_control[
                                             len(short.force_control) // 2:])[0]],
                               [0.0, 0.0, -0.02], atol=1e-12)
    with pytest.raises(ValueError, match="line_length: expected one length or one per line"):
        raster_trajectory(robot, lines=[0.0, 0.05], line_length=[0.04, 0.02, 0.01])


def test_circle_touch_and_go(robot):
    plain = circle_trajectory(robot, turns=0.25, wait_for_contact=True)
    traj = circle_trajectory(robot, turns=0.25, wait_for_contact=True, lift_every=5.0,
                             lift=0.03, lift_time=1.0, pause=1.0, settle=0.5)
    h = traj.h
    # 20 s of circle: lift-offs after 5, 10 and 15 s and a last one at the end
    off = ~traj.force_control
    starts = np.flatnonzero(off & ~np.concatenate([[False], off[:-1]]))
    assert starts.size == 4
    # each lift rises 30 mm along the start tool axis and comes back to where it left
    z0 = traj.tcp2base[0, :3, 2]
    p = traj.tcp2base[:, :3, 3]
    for a in starts[:3]:
        depth = (p[a:a + round(3.0 / h)] - p[a - 1]) @ z0
        assert depth.min() == pytest.approx(-0.03)
        back = a + round(2.0 / h)  # up 1 s, pause 1 s, down 1 s
        np.testing.assert_allclose(p[back + round(1.0 / h) - 1], p[a - 1], atol=1e-12)
    # the path itself is the plain circle, interrupted
    on_path = traj.force_control & np.concatenate([[True], np.any(np.diff(p, axis=0) != 0, 1)])
    np.testing.assert_allclose(p[on_path][-1], plain.tcp2base[-1, :3, 3], atol=1e-12)
    # a wait for contact at the start and after each of the three inner lift-offs
    assert traj.wait.sum() == 4
    # the session ends lifted, in free air
    assert off[-1] and (p[-1] - plain.tcp2base[-1, :3, 3]) @ z0 == pytest.approx(-0.03)
    with pytest.raises(ValueError, match="lift_every"):
        circle_trajectory(robot, lift_every=-1.0)


def test_raster_rejects_axial_direction(robot):
    with pytest.raises(ValueError, match="line_direction: must not be parallel"):
        raster_trajectory(robot, line_direction=(0.0, 1.0, 0.0))


def test_waypoint_file_joints(robot, tmp_path):
    f = tmp_path / "w.txt"
    f.write_text("% kind: joints_deg\n0 0 0 0 90 90 0 1\n2 0 5 0 90 90 0 1\n")
    traj = load_waypoints(robot, f)
    assert traj.n == 401
    np.testing.assert_allclose(np.degrees(traj.joints[-1, 1]), 5.0)
    np.testing.assert_allclose(np.degrees(traj.joints[200, 1]), 2.5)
    assert traj.force_control.all()


def test_waypoint_file_tcp(robot, tmp_path):
    f = tmp_path / "w.txt"
    start = forward_kinematics(robot, np.asarray(THESIS_START), "tcp")[:3, 3] * 1000
    f.write_text("% kind: tcp_mm\n% overlay: tool\n"
                 f"0 {start[0]} {start[1]} {start[2]}\n"
                 f"1 {start[0] + 10} {start[1]} {start[2]}\n")
    traj = load_waypoints(robot, f, speed=2.0)
    assert traj.overlay == "tool" and traj.n == 101
    np.testing.assert_allclose(traj.tcp2base[-1, :3, 3] * 1000 - start, [10, 0, 0], atol=1e-9)


@pytest.mark.parametrize(("text", "message"), [
    ("% kind: joints_deg\n0 1 2\n",
     r"w\.txt:2: expected 7 to 9 numbers for kind joints_deg, got 3"),
    ("% kind: nope\n0 1 2\n", r"w\.txt:2: unknown kind 'nope'"),
    ("0 0 0 0 90 90 0\n0 0 0 0 90 90 0\n", r"waypoint 2: times must increase"),
    ("0 0 0 0 90 x 0\n", r"w\.txt:1: expected numbers"),
    ("% only a header\n", r"no waypoints found"),
])
def test_waypoint_file_errors(robot, tmp_path, text, message):
    f = tmp_path / "w.txt"
    f.write_text(text)
    with pytest.raises(TrajectoryFileError, match=message):
        load_waypoints(robot, f)


def test_variable_gain_and_search_speed(robot):
    # thesis eq. 7: varK = K (-atan(Fz)/pi + 1/2); in free air (Fz = 0) the PI
    # searches at |K/2| * |Fref| / Ti = 0.5 mm/N * 4 N / 0.5 s = 4 mm/s
    ctrl = ForceController(robot, hold_trajectory(robot, duration=2.0))
    arm = ctrl.arm
    p0 = np.asarray(arm.tcp_pose(THESIS_START)[3])
    x, y, z, _ = arm.sensor_pose(THESIS_START)
    # what the zeroed sensor reads in free air: the payload's weight minus the reset
    g = ctrl._gravity_force(x[2], y[2], z[2])
    reading = tuple(np.array((*g, 0, 0, 0)) - np.array((*ctrl.reset_g, 0, 0, 0)))
    for k in range(200):
        ctrl.step(k * ctrl.h, reading, (x[2], y[2], z[2]))
    moved = (np.asarray(ctrl.pos) - p0) @ np.asarray(z)
    # P part 2 mm plus the integral: 2 mm + 4 mm/s * 1 s
    assert moved == pytest.approx(0.002 + 0.004 * 200 * ctrl.h, rel=1e-6)


def test_limitedjoints_keeps_last_references(robot):
    # a joint trajectory that jumps 10 degrees in one sample breaks 50 deg/s
    t = np.array([0.0, 0.5, 0.505, 1.0])
    q = np.tile(np.asarray(THESIS_START), (4, 1))
    q[2:, 0] = math.radians(10.0)
    traj = joint_trajectory(robot, t, q, force_control=False)
    ctrl = ForceController(robot, traj, ControllerParams(reference_filter_time=0.0))
    x, y, z, _ = ctrl.arm.sensor_pose(THESIS_START)
    sent = [list(ctrl.step(k * ctrl.h, (0.0,) * 6, (x[2], y[2], z[2]))) for k in range(150)]
    assert ctrl.events and ctrl.events[0].reason == "speed"
    assert "q1" in ctrl.events[0].detail
    # references stay at the last valid values (the thesis' limitedjoints)
    np.testing.assert_allclose(sent[-1], THESIS_START, atol=1e-12)


def test_limitedjoints_position_limit(robot):
    t = np.array([0.0, 3.0])
    q = np.tile(np.asarray(THESIS_START), (2, 1))
    q[1, 4] = math.radians(105.0)  # beyond |q5| < 100 deg, slowly
    traj = joint_trajectory(robot, t, q, force_control=False)
    ctrl = ForceController(robot, traj)
    x, y, z, _ = ctrl.arm.sensor_pose(THESIS_START)
    for k in range(600):
        sent = ctrl.step(k * ctrl.h, (0.0,) * 6, (x[2], y[2], z[2]))
    assert any(e.reason == "position" and "q5" in e.detail for e in ctrl.events)
    assert math.degrees(sent[4]) < 100.0


def test_params_validation():
    with pytest.raises(ValueError, match="integral_time: expected a positive number"):
        ControllerParams(integral_time=0.0)
