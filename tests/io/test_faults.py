"""Sensor faults taken for data: stuck, clipped and frozen channels (issue 13).

A frozen, unplugged or saturated sensor, or a joint encoder that stops while
the reference moves, must be refused by ``fit`` and ``calibrate payload``
with a one-line error naming the file, the channels and the time range, and
shown as a warning by ``info``; real sample logs and simulated sessions must
pass.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest

from surfid.cli import main
from surfid.errors import SensorFaultError, SurfidError
from surfid.io import read_log, write_log
from surfid.io.faults import FaultLimits, check_faults, detect_faults

SAMPLES = ("thesis_cylinder.txt", "thesis_plane.mat", "sphere.txt", "multi.txt",
           "q5_sweep.txt", "plane_touch.plog")


@pytest.fixture(scope="module")
def sweep(robot, repo_dir):
    """The payload sweep sample log (no reference columns), read."""
    [log] = read_log(repo_dir / "sample_logs" / "q5_sweep.txt", robot)
    return log


@pytest.fixture(scope="module")
def sphere(robot, repo_dir):
    """The sphere sample log (all 31 columns, with the joint references), read."""
    [log] = read_log(repo_dir / "sample_logs" / "sphere.txt", robot)
    return log


def _with_wrench(log, wrench):
    return dataclasses.replace(log, wrench=wrench, valid=None)


# ---------------------------------------------------------------------------
# refused


def test_frozen_sensor_refused_by_fit_naming_file_channels_and_time(sweep, robot, tmp_path,
                                                                   runner):
    w = np.tile(np.asarray(sweep.wrench)[0], (sweep.n, 1))  # every row the first reading
    path = tmp_path / "frozen.txt"
    write_log(_with_wrench(sweep, w), path, robot, format="exc")
    before = path.read_bytes()
    res = runner.invoke(main, ["fit", str(path), "-o", str(tmp_path / "out")])
    assert res.exit_code != 0
    msg = res.output.strip().splitlines()[-1]
    print(msg)
    assert str(path) in msg
    assert "fx, fy, fz, mx, my, mz constant" in msg
    assert f"t = 0.000..{sweep.t[-1]:.3f} s" in msg
    assert "surface" not in res.output
    assert not (tmp_path / "out").exists()
    assert path.read_bytes() == before
    assert isinstance(res.exception, SystemExit)  # a clean error, not a traceback


def test_issue_constant_raw_wrench_is_not_fitted(repo_dir, tmp_path, runner):
    # the issue's case: every data line of a real log with the same six raw wrench
    # values (before: exit 0 and surfaces fitted to the gravity-compensation residue)
    out = []
    for line in (repo_dir / "sample_logs" / "multi.txt").read_text().splitlines():
        if line.startswith("%") or not line.strip():
            out.append(line)
        else:
            out.append(" ".join([*line.split()[:-6], "0.5", "-0.3", "2.0", "0.01", "0.02",
                                 "0.0"]))
    path = tmp_path / "constant.txt"
    path.write_text("\n".join(out) + "\n")
    res = runner.invoke(main, ["fit", str(path), "-o", str(tmp_path / "out")])
    assert res.exit_code == 1 and isinstance(res.exception, SystemExit)
    assert "surface(s)" not in res.output
    assert re.search(r"constant\.txt: sensor channel\(s\) stuck: fx, fy, fz, mx, my, mz "
                     r"constant over t = 0\.000\.\.65\.7\d\d s \(run 0\)", res.output)
    assert len(res.output.strip().splitlines()) == 1


def test_frozen_sensor_refused_by_calibrate_payload(sweep, robot, tmp_path, runner):
    w = np.tile(np.asarray(sweep.wrench)[100], (sweep.n, 1))
    path = tmp_path / "frozen.txt"
    write_log(_with_wrench(sweep, w), path, robot, format="exc")
    res = runner.invoke(main, ["calibrate", "payload", str(path)])
    assert res.exit_code != 0
    assert isinstance(res.exception, SystemExit)
    assert str(path) in res.output and "constant" in res.output
    assert "refusing to calibrate the payload" in res.output
    assert "mass" not in res.output


def test_frozen_sensor_is_a_warning_in_info(sweep, robot, tmp_path, runner):
    w = np.tile(np.asarray(sweep.wrench)[0], (sweep.n, 1))
    path = tmp_path / "frozen.txt"
    write_log(_with_wrench(sweep, w), path, robot, format="exc")
    res = runner.invoke(main, ["info", str(path)])
    assert res.exit_code == 0, res.output
    assert "warning: " in res.output and "stuck: fx, fy, fz, mx, my, mz constant" in res.output


def test_one_channel_stuck_over_a_stretch(sweep, robot):
    w = np.array(sweep.wrench)
    i0, i1 = np.searchsorted(sweep.t, [5.0, 15.0])
    w[i0:i1, 1] = w[i0, 1]  # fy holds one value from 5 s to 15 s
    log = _with_wrench(sweep, w)
    faults = detect_faults(log, robot)
    assert [(f.kind, f.channels) for f in faults] == [("stuck", ("fy",))]
    assert faults[0].t_start == pytest.approx(sweep.t[i0])
    assert faults[0].t_stop == pytest.approx(sweep.t[i1 - 1])
    with pytest.raises(SensorFaultError, match=r"q5_sweep\.txt: sensor channel\(s\) stuck: fy "
                                               r"constant over t = 5\.000\.\.14\.995 s"):
        check_faults(log, robot)


def test_channel_far_quieter_than_stated_is_stuck(sweep, robot):
    # an unplugged channel reading only its electronics: noise 1e-3 N, not 0.7 N
    w = np.array(sweep.wrench)
    w[:, 2] = -2.0 + np.random.default_rng(1).normal(0.0, 1e-3, sweep.n)
    [fault] = detect_faults(_with_wrench(sweep, w), robot)
    assert fault.channels == ("fz",) and "below 1% of the stated 0.7 N" in fault.detail
    # the same channel passes if the robot file says the sensor is that quiet
    quiet = dataclasses.replace(robot, sensor=dataclasses.replace(robot.sensor,
                                                                  noise_force=1e-3))
    assert detect_faults(_with_wrench(sweep, w), quiet) == ()


def test_clipped_at_the_range_refused(sphere, robot):
    w = np.array(sphere.wrench)
    w[3000:3012, 2] = -robot.sensor.force_range  # a bump saturating fz for 60 ms
    log = _with_wrench(sphere, w)
    [fault] = detect_faults(log, robot)
    assert fault.kind == "clipped" and fault.channels == ("fz",)
    assert "at the stated range ±400 N (12 samples)" in fault.detail
    with pytest.raises(SensorFaultError, match=r"sphere\.txt: sensor channel\(s\) clipped: fz "
                                               r"at the stated range"):
        from surfid.pipeline import analyse_logs

        analyse_logs([log], robot)


def test_torque_flat_top_is_clipped(sphere, robot):
    w = np.array(sphere.wrench)
    w[5000:5004, 5] = 2.5  # mz sits on its largest value, 4 samples: clipped electronics
    [fault] = detect_faults(_with_wrench(sphere, w), robot)
    assert (fault.kind, fault.channels) == ("clipped", ("mz",))
    assert "flat at 2.5 N·m (4 samples)" in fault.detail


def test_joint_frozen_while_reference_moves(sphere, robot, tmp_path, runner):
    q, qr = np.array(sphere.q), np.asarray(sphere.q_ref)
    # the joint whose reference moves most over 10..20 s; its encoder stops there
    i0, i1 = np.searchsorted(sphere.t, [10.0, 20.0])
    j = int(np.argmax(np.ptp(qr[i0:i1], axis=0)))
    assert np.ptp(qr[i0:i1, j]) > math.radians(2)
    q[i0:i1, j] = q[i0, j]
    log = dataclasses.replace(sphere, q=q, valid=None)
    [fault] = detect_faults(log, robot)
    assert fault.kind == "joint_frozen" and fault.channels == (robot.joint_names[j],)
    assert fault.t_start == pytest.approx(sphere.t[i0])
    path = tmp_path / "stopped_encoder.txt"
    write_log(log, path, robot, format="exc")
    res = runner.invoke(main, ["fit", str(path), "-o", str(tmp_path / "out")])
    assert res.exit_code != 0 and isinstance(res.exception, SystemExit)
    print(res.output.strip())
    assert str(path) in res.output
    assert f"joint(s) not moving while the reference moves: {robot.joint_names[j]}" in res.output
    assert "t = 10.000..19.995 s" in res.output


def test_joints_frozen_over_a_whole_short_run(sphere, robot):
    """A run shorter than ``min_duration`` whose joints never move while the
    reference does is a fault too (the fuzz suite's short excerpt)."""
    i0, i1 = np.searchsorted(sphere.t, [10.0, 11.5])  # 1.5 s < min_duration 2 s
    part = dataclasses.replace(
        sphere, t=np.asarray(sphere.t)[i0:i1], q=np.tile(np.asarray(sphere.q)[i0], (i1 - i0, 1)),
        q_ref=np.asarray(sphere.q_ref)[i0:i1], wrench=np.asarray(sphere.wrench)[i0:i1],
        qd=None, tau=None, valid=None)
    moved = np.ptp(np.asarray(sphere.q_ref)[i0:i1], axis=0)
    assert np.max(moved) > FaultLimits().ref_motion
    faults = detect_faults(part, robot)
    assert faults and all(f.kind == "joint_frozen" for f in faults)
    assert {f.channels[0] for f in faults} == {
        robot.joint_names[j] for j in np.flatnonzero(moved >= FaultLimits().ref_motion)}


def test_the_error_is_a_surfid_error_with_the_path(sweep, robot):
    log = _with_wrench(sweep, np.zeros((sweep.n, 6)))
    with pytest.raises(SurfidError) as info:
        check_faults([log], robot, action="fit")
    assert isinstance(info.value, SensorFaultError)
    assert info.value.path == sweep.source
    assert "\n" not in str(info.value)


# ---------------------------------------------------------------------------
# accepted: no false alarms


@pytest.mark.parametrize("name", SAMPLES)
def test_sample_logs_have_no_fault(name, robot, repo_dir):
    for log in read_log(repo_dir / "sample_logs" / name, robot):
        assert detect_faults(log, robot) == ()


def test_simulated_sessions_have_no_fault(robot):
    from surfid.sim import (
        SensorNoise,
        default_trajectory,
        load_scene,
        simulate_payload_sweep,
        simulate_probing,
    )

    scene = load_scene("plane", robot)
    # the default session; a long hold at the start pose (free air, then contact)
    for kind in (None, "hold"):
        res = simulate_probing(robot, scene, default_trajectory(robot, "plane", kind=kind,
                                                                speed=4.0),
                               rng=11, duration=15.0)
        assert detect_faults(res.log, robot) == (), kind
    # a payload sweep: the robot holds still at each pose
    res = simulate_payload_sweep(robot, dwell=3.0, move_time=0.5, rng=12)
    assert detect_faults(res.log, robot) == ()
    # a quantised sensor with legitimately small noise: 0.02 N on 0.01 N steps, 1 mN·m
    # on 1 mN·m steps (values repeat often)
    from surfid.sim.simulate import LogResolution

    quiet = SensorNoise(force_sigma=0.02, moment_sigma=0.001, drift_force_sigma=0.0,
                        drift_moment_sigma=0.0)
    res = simulate_probing(robot, scene, default_trajectory(robot, "plane", kind="hold",
                                                            speed=4.0),
                           rng=13, duration=15.0, noise=quiet,
                           resolution=LogResolution(force=0.01, moment=0.01))
    w = np.asarray(res.log.wrench)
    assert np.mean(np.diff(w[:, 0]) == 0) > 0.1  # many repeated values
    assert detect_faults(res.log, robot) == ()


def test_a_constant_reference_with_a_still_joint_is_not_a_fault(sphere, robot):
    # a joint holding still with its reference also still (a hold) is fine; and
    # the test only looks at joints when the log has references
    assert detect_faults(sphere, robot) == ()
    no_ref = dataclasses.replace(sphere, q_ref=None)
    q = np.array(no_ref.q)
    q[:, 0] = q[0, 0]
    assert detect_faults(dataclasses.replace(no_ref, q=q), robot) == ()


def test_limits_are_keyword_settings(sweep, robot):
    w = np.array(sweep.wrench)
    i0, i1 = np.searchsorted(sweep.t, [5.0, 6.0])  # 1 s stuck: shorter than the default 2 s
    w[i0:i1, 0] = w[i0, 0]
    log = _with_wrench(sweep, w)
    assert detect_faults(log, robot) == ()
    [fault] = detect_faults(log, robot, limits=FaultLimits(min_duration=0.5))
    assert fault.channels == ("fx",)


# ---------------------------------------------------------------------------
# the stated noise in the robot file


def test_noise_keys_parsed_with_defaults_and_checked(robot):
    from surfid.errors import RobotFileError
    from surfid.robot import robot_from_toml
    from surfid.robot.files import NOISE_FORCE_N, NOISE_TORQUE_NM

    assert (robot.sensor.noise_force, robot.sensor.noise_torque) == (0.7, 0.02)
    text = robot.toml_text
    without = "\n".join(line for line in text.splitlines()
                        if not line.startswith(("noise_force_N", "noise_torque_Nm")))
    bare = robot_from_toml(without, "cell.toml")
    assert (bare.sensor.noise_force, bare.sensor.noise_torque) == (NOISE_FORCE_N,
                                                                   NOISE_TORQUE_NM)
    bad = text.replace("noise_torque_Nm = 0.02", "noise_torque_Nm = -0.5")
    with pytest.raises(RobotFileError, match=r"cell\.toml: sensor\.noise_torque_Nm: expected "
                                             r"a non-negative finite number, got -0\.5"):
        robot_from_toml(bad, "cell.toml")
    off = robot_from_toml(text.replace("noise_force_N = 0.7", "noise_force_N = 0.0"), "c")
    assert off.sensor.noise_force == 0.0
