"""The Cramér-Rao bound of a probing session (``surfid.fit.crlb.probing_crlb``).

Checked against closed forms for a plane probed with the tool along its normal
(derived here, not from the code), and the simulator's drift covariance
(``SensorNoise.drift_covariance``) against a Monte Carlo of the simulator's own
noise stream.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose

from surfid.fit.crlb import probing_crlb
from surfid.fit.primitives import Plane
from surfid.sim.sensor import NoiseStream, SensorNoise

SIGMA = 0.7  # [N] white force noise per axis and sample
K = 350.0  # [N/m] spring
F = 4.0  # [N] normal force


def plane_session(n_side=20):
    g = np.linspace(-0.05, 0.05, n_side)
    u, v = np.meshgrid(g, g)
    x = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)])
    n = np.tile([0.0, 0.0, 1.0], (x.shape[0], 1))
    # S: z_S into the surface (-n), x_S, y_S along base x, -y
    rot = np.tile(np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]),
                  (x.shape[0], 1, 1))
    t = np.linspace(0.0, 10.0, x.shape[0])
    return x, n, rot, t


def test_plane_without_drift_is_points_plus_normals():
    # distance noise sigma / k per sample (the compression), normal noise sigma / F per
    # tangent axis: offset variance (sigma/k)^2 / N, tilt information
    # sum(u^2) / (sigma/k)^2 + N / (sigma/F)^2
    x, n, rot, t = plane_session()
    plane = Plane(normal=[0, 0, 1], offset=0.0)
    b = probing_crlb(plane, x, n, rot, np.full(len(x), F), t, force_sigma=SIGMA,
                     spring_constant=K, push=[0, 0, 1])
    sd, sn, nn = SIGMA / K, SIGMA / F, len(x)
    frame_x = x - x.mean(axis=0)
    assert_allclose(b.stderr["offset"], sd / math.sqrt(nn), rtol=1e-6)
    for j, name in ((0, "tilt_x"), (1, "tilt_y")):
        info = np.sum(frame_x[:, j] ** 2) / sd**2 + nn / sn**2
        assert_allclose(b.stderr[name], 1.0 / math.sqrt(info), rtol=1e-6)


def test_plane_with_a_constant_offset_seen_in_free_air():
    # a constant sensor offset b (one drift node, no prior) and M free-air samples,
    # each reading b + e: b is known to sigma / sqrt(M); b_z shifts every point by
    # b_z / k (offset variance (sigma/k)^2 (1/N + 1/M)); b_x, b_y turn every normal by
    # b / F, so the normals fix the tilt only as well as their mean minus b / F:
    # variance (sigma/F)^2 (1/N + 1/M)
    x, n, rot, t = plane_session()
    plane = Plane(normal=[0, 0, 1], offset=0.0)
    m_free = 300
    b = probing_crlb(plane, x, n, rot, np.full(len(x), F), t, force_sigma=SIGMA,
                     spring_constant=K, push=[0, 0, 1], free_times=np.linspace(0, 10, m_free),
                     drift_nodes=[5.0])
    sd, sn, nn = SIGMA / K, SIGMA / F, len(x)
    frame_x = x - x.mean(axis=0)
    assert_allclose(b.stderr["offset"], sd * math.sqrt(1 / nn + 1 / m_free), rtol=1e-6)
    for j, name in ((0, "tilt_x"), (1, "tilt_y")):
        info = np.sum(frame_x[:, j] ** 2) / sd**2 + 1.0 / (sn**2 * (1 / nn + 1 / m_free))
        assert_allclose(b.stderr[name], 1.0 / math.sqrt(info), rtol=1e-6)


def test_friction_along_one_direction_leaves_that_tilt_to_the_points():
    # an unknown friction coefficient turns every normal along the (fixed) sliding
    # direction x: the normals then say nothing about tilt_x, whose variance is the
    # points' alone, (sigma/k)^2 / sum(u^2); tilt_y keeps the normals
    x, n, rot, t = plane_session()
    plane = Plane(normal=[0, 0, 1], offset=0.0)
    s = np.tile([1.0, 0.0, 0.0], (len(x), 1))
    b = probing_crlb(plane, x, n, rot, np.full(len(x), F), t, force_sigma=SIGMA,
                     spring_constant=K, push=[0, 0, 1], sliding_direction=s)
    sd, sn, nn = SIGMA / K, SIGMA / F, len(x)
    frame_x = x - x.mean(axis=0)
    assert_allclose(b.stderr["tilt_x"], sd / math.sqrt(np.sum(frame_x[:, 0] ** 2)), rtol=1e-6)
    info_y = np.sum(frame_x[:, 1] ** 2) / sd**2 + nn / sn**2
    assert_allclose(b.stderr["tilt_y"], 1.0 / math.sqrt(info_y), rtol=1e-6)


def test_drift_covariance_matches_the_simulators_noise_stream():
    # Monte Carlo of the simulator's own drift (OU through the thermal lag, zero at the
    # reset), short time constants so that 15 s cover the transient and the stationary part
    noise = SensorNoise(drift_force_sigma=0.5, drift_time=5.0, drift_smoothing=2.0)
    dt, steps, reps = 0.01, 1500, 600
    times = np.array([1.0, 4.0, 8.0, 14.9])
    idx = np.round(times / dt).astype(int)
    rng = np.random.default_rng(7)
    draws = np.empty((reps, times.size))
    for r in range(reps):
        _, drift = NoiseStream(noise, dt, rng.spawn(1)[0]).next_arrays(steps)
        draws[r] = drift[idx, 0]
    emp = draws.T @ draws / reps
    cov = noise.drift_covariance(times, dt=dt)
    # sampling error of a covariance from 600 draws: about sqrt(2 / 600) = 6 % of the
    # variances; 4 standard errors
    scale = np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    assert np.all(np.abs(emp - cov) < 0.25 * scale)
    assert cov[0, 0] < cov[-1, -1] < 0.5**2 * 1.01  # grows from zero at the reset
