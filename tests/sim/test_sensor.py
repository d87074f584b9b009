"""The simulated JR3: gravity and zeroing conventions, noise and drift."""

from __future__ import annotations

import numpy as np
import pytest

from surfid.robot import load_robot
from surfid.sim import Scene, SensorNoise, joint_trajectory, sensor_readings, simulate_probing
from surfid.sim.sensor import NoiseStream, draw_noise
from surfid.wrench.gravity import compensate_gravity, gravity_wrench, reset_wrench


def test_white_noise_statistics():
    noise = SensorNoise(force_sigma=0.7, moment_sigma=0.02, drift_force_sigma=0.0,
                        drift_moment_sigma=0.0)
    white, drift = draw_noise(noise, 50_000, 1e-3, np.random.default_rng(0))
    np.testing.assert_allclose(white.std(axis=0), [0.7] * 3 + [0.02] * 3, rtol=0.02)
    np.testing.assert_allclose(drift, 0.0)


def test_drift_is_slow_and_starts_at_zero():
    noise = SensorNoise(drift_force_sigma=0.5, drift_time=300.0, drift_smoothing=0.0)
    runs = np.stack([draw_noise(noise, 10_000, 0.01, np.random.default_rng(s))[1]
                     for s in range(200)])
    assert np.all(runs[:, 0] == 0.0)
    # Ornstein-Uhlenbeck from 0: var(t) = sigma^2 (1 - exp(-2 t / tau))
    t = 99.99
    expect = 0.5 * np.sqrt(1 - np.exp(-2 * t / 300.0))
    assert runs[:, -1, :3].std() == pytest.approx(expect, rel=0.1)
    # slow: the step-to-step change is tiny compared with the white noise
    assert np.abs(np.diff(runs[0, :, 0])).max() < 0.02


def test_drift_through_the_thermal_lag():
    # OU x (correlation time tau, scaled by sqrt((tau + L) / tau)) through a first-order
    # lag L: var(y) = var(x) tau / (tau + L) = sigma^2 stationary, and y' = (x - y) / L
    # has var(x - y) / L^2 = sigma^2 / (L tau): over 1 s the offset moves
    # sigma / sqrt(L tau) = 5.3 mN, against sigma sqrt(2 / tau) = 41 mN without the lag
    sigma, tau, lag = 0.5, 300.0, 30.0
    noise = SensorNoise(drift_force_sigma=sigma, drift_time=tau, drift_smoothing=lag)
    runs = np.stack([draw_noise(noise, 4000, 1.0, np.random.default_rng(s))[1][:, :3]
                     for s in range(60)])
    assert np.all(runs[:, 0] == 0.0)
    late = runs[:, 2000:]  # more than 6 tau after the reset: stationary
    assert late.std() == pytest.approx(sigma, rel=0.1)
    step = np.diff(late, axis=1)
    assert step.std() == pytest.approx(sigma / np.sqrt(lag * tau), rel=0.1)
    rough = np.stack([draw_noise(SensorNoise(drift_force_sigma=sigma, drift_time=tau,
                                             drift_smoothing=0.0), 4000, 1.0,
                                 np.random.default_rng(s))[1][2000:, :3] for s in range(60)])
    assert np.diff(rough, axis=1).std() == pytest.approx(sigma * np.sqrt(2 / tau), rel=0.1)


def test_stream_chunks_do_not_change_the_noise():
    noise = SensorNoise()
    w, d = draw_noise(noise, 5000, 1e-3, np.random.default_rng(4))
    s = NoiseStream(noise, 1e-3, np.random.default_rng(4), chunk=777)
    got = np.concatenate([np.asarray(s.next_chunk()) for _ in range(7)])[:5000]
    np.testing.assert_allclose(got, w + d, atol=1e-15)


def test_readings_follow_the_wrench_conventions(robot):
    # a joint trajectory through several orientations, in free air, no noise:
    # the log equals gravity(q) - reset, exactly as surfid.wrench.gravity defines them
    t = np.array([0.0, 3.0, 7.0, 11.0, 12.0])  # below the 50 deg/s limit
    q = np.radians([[0, 0, 0, 0, -90, 0], [10, 20, -5, 30, -30, 45],
                    [-20, -10, 30, -60, 20, -90], [0, 0, 0, 0, 90, 0], [0, 0, 0, 0, 90, 0]])
    traj = joint_trajectory(robot, t, q)
    res = simulate_probing(robot, Scene(name="air"), traj, noise=SensorNoise.none(),
                           resolution=None)
    log = res.log
    assert not res.truth.events
    expect = gravity_wrench(robot, log.q) - reset_wrench(robot)
    np.testing.assert_allclose(log.wrench, expect, atol=1e-9)
    np.testing.assert_allclose(sensor_readings(robot, log.q, np.zeros_like(log.wrench)),
                               expect, atol=1e-12)
    np.testing.assert_allclose(compensate_gravity(robot, log.q, log.wrench), 0.0, atol=1e-9)
    # at the reset pose (the last waypoint) the zeroed sensor reads zero
    np.testing.assert_allclose(log.wrench[-1], 0.0, atol=1e-3)


def test_true_payload_may_differ_from_the_model(robot):
    import dataclasses

    heavy = dataclasses.replace(robot.payload, mass=6.7)
    traj = joint_trajectory(robot, [0.0, 1.0], np.radians([[0, 0, 0, 0, 0, 0]] * 2))
    res = simulate_probing(robot, Scene(name="air"), traj, noise=SensorNoise.none(),
                           payload=heavy, resolution=None)
    # q = 0: gravity across z_S; the reset removed 6.7 kg along z_S
    expect = gravity_wrench(robot, res.log.q, heavy) - reset_wrench(robot, heavy)
    np.testing.assert_allclose(res.log.wrench, expect, atol=1e-9)
    assert res.truth.payload.mass == 6.7


def test_saturation_at_the_range():
    robot = load_robot("irb2000")
    from surfid.sim.sensor import SensorModel

    model = SensorModel(robot, robot.payload, (0.0, 0.0, -1.0))
    clipped = model.clip((500.0, -450.0, 10.0, 50.0, -1.0, 0.0))
    assert clipped == (400.0, -400.0, 10.0, 40.0, -1.0, 0.0)
