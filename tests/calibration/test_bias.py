"""Bias-drift estimation on a synthetic probing log with contacts and a known drift."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.calibration import estimate_bias_drift, free_air_mask, remove_bias_drift
from surfid.errors import CalibrationError
from surfid.io.records import ProbeLog
from surfid.robot import load_robot
from surfid.wrench.gravity import compensate_gravity
from tests.robot.reference import irb2000_sensor

D = math.pi / 180
MASS, COG, G = 7.0, (0.0, 0.0, 0.139), 9.81  # lab-setup.md
FS = 200.0
ROBOT = load_robot("irb2000")
CONTACT = np.array([0.6, -0.4, -4.0, 0.0, 0.0, 0.0])  # thesis: F_ref = -4 N along the tool


def weight_in_s(q):
    """Gravity wrench in S by hand: F = m R^T (0,0,-g), M = r x F written out."""
    r = irb2000_sensor(q)[:3, :3]
    f = MASS * r.T @ np.array([0.0, 0.0, -G])
    c = COG
    m = [c[1] * f[2] - c[2] * f[1], c[2] * f[0] - c[0] * f[2], c[0] * f[1] - c[1] * f[0]]
    return np.r_[f, m]


def true_drift(t):
    """Slow offset: linear in fx, a slow sine in fz, small torque drift [N, N·m]."""
    out = np.zeros((t.size, 6))
    out[:, 0] = 0.8 * t / t[-1]
    out[:, 2] = 0.5 * np.sin(2 * np.pi * t / 120.0)
    out[:, 3] = 0.02 * t / t[-1]
    return out


def probing_log(rng, duration=60.0, moving=True):
    """A log with contacts of 4 s every 10 s; the wrist slowly tilts (q5 40° -> 80°)."""
    t = np.arange(0, duration, 1 / FS)
    q = np.zeros((t.size, 6))
    q[:, 4] = (40 + (40 * t / duration if moving else 0)) * D
    q[:, 3] = 0.2
    reset = weight_in_s(np.array([0, 0, 0, 0, 90 * D, 0]))
    cache = {}
    w = np.array([cache.setdefault(qi.tobytes(), weight_in_s(qi)) for qi in q]) - reset
    in_contact = ((t % 10.0) > 4.0) & ((t % 10.0) < 8.0)
    ramp = np.clip(np.minimum((t % 10.0) - 4.0, 8.0 - (t % 10.0)) / 0.1, 0, 1)  # 0.1 s ramps
    w += (ramp * in_contact)[:, None] * CONTACT
    w += true_drift(t)
    w += rng.normal(size=w.shape) * np.r_[[0.5] * 3, [0.02] * 3]
    return ProbeLog(t=t, q=q, wrench=w, source="synthetic"), in_contact


@pytest.fixture(scope="module")
def probing():
    """The 60 s log, built once (the hand-written model runs per sample)."""
    return probing_log(np.random.default_rng(2000))


def test_drift_is_estimated_and_interpolated_across_contacts(probing, capsys):
    log, in_contact = probing
    bias = estimate_bias_drift(ROBOT, log.t, log.q, log.wrench)
    truth = true_drift(log.t)
    err = bias.offset(log.t) - truth
    with capsys.disabled():
        print(f"\n[bias] drift estimated {np.round(bias.drift, 3).tolist()}, true "
              f"{np.round(np.ptp(truth[(log.t > 1) & (log.t < 59)], axis=0), 3).tolist()}; "
              f"max |offset error| force {np.abs(err[:, :3]).max():.3f} N in contact "
              f"{np.abs(err[in_contact, :3]).max():.3f} N")
    # contacts are not free air; free air is found
    assert bias.n_contact >= np.count_nonzero(in_contact)
    assert len(bias.stretches) == 7  # before, between and after the six contacts
    # the drift size per axis (max - min of the knots) matches the true one
    assert bias.drift_force[0] == pytest.approx(0.8, abs=0.15)
    assert bias.drift_force[1] < 0.2  # no drift in fy: only the noise of ~13 medians (±0.03 N)
    assert bias.drift_torque[0] == pytest.approx(0.02, abs=0.005)
    # the interpolated offset follows the drift through the contacts
    assert np.abs(err[:, :3]).max() < 0.15
    assert np.abs(err[:, 3:]).max() < 0.006


def test_remove_bias_drift_recovers_the_contact_force(probing):
    log, in_contact = probing
    fixed, bias = remove_bias_drift(ROBOT, log)
    note = fixed.notes[-1]
    assert note.kind == "repair" and note.step == "wrench"
    assert "bias drift removed" in note.message and "drift (max-min)" in note.message
    comp = compensate_gravity(ROBOT, fixed.q, fixed.wrench)
    core = in_contact & (((log.t % 10.0) > 4.3) & ((log.t % 10.0) < 7.7))
    mean_err = comp[core].mean(axis=0) - CONTACT
    assert np.all(np.abs(mean_err[:3]) < 0.1)  # noise 0.5 N, ~2000 samples
    assert np.all(np.abs(comp[~in_contact, :3].mean(axis=0)) < 0.05)
    # without the drift removal, the contact is off by the drift
    raw = compensate_gravity(ROBOT, log.q, log.wrench)
    assert abs(raw[core, 0].mean() - CONTACT[0]) > 0.3
    d = bias.to_dict()
    assert set(d["drift"]) == {"fx", "fy", "fz", "mx", "my", "mz"}


def test_linear_interpolation_and_given_free_air_mask(rng):
    log, in_contact = probing_log(rng, moving=False)  # one pose: the model runs once
    bias = estimate_bias_drift(ROBOT, log.t, log.q, log.wrench, free_air=~in_contact,
                               method="linear", chunk=0.0)
    assert bias.method == "linear"
    assert bias.knots.shape == (7, 6)  # one knot per free-air stretch
    assert_allclose(bias.offset(log.t[[0]])[0], bias.knots[0])  # constant before the first
    assert_allclose(bias.offset(log.t[[-1]])[0], bias.knots[-1])  # and after the last


def test_free_air_mask_finds_the_contacts(probing):
    log, in_contact = probing
    free = free_air_mask(ROBOT, log.t, log.q, log.wrench)
    assert not np.any(free & in_contact)
    assert np.count_nonzero(free) > 0.8 * np.count_nonzero(~in_contact)


def test_invalid_samples_are_left_alone(rng):
    log, _ = probing_log(rng, duration=20.0)
    w = np.array(log.wrench)
    w[500:520] = np.nan
    log = ProbeLog(t=log.t, q=log.q, wrench=w)
    fixed, _ = remove_bias_drift(ROBOT, log)
    assert np.all(np.isnan(fixed.wrench[500:520]))
    assert np.all(np.isfinite(fixed.wrench[fixed.valid]))


def test_errors(rng):
    log, _in_contact = probing_log(rng, duration=20.0)
    with pytest.raises(CalibrationError, match=r"no free-air stretch of at least 0\.5 s"):
        estimate_bias_drift(ROBOT, log.t, log.q, log.wrench, free_air=np.zeros(log.n, bool))
    with pytest.raises(ValueError, match="method: expected 'smooth', 'pchip' or 'linear'"):
        estimate_bias_drift(ROBOT, log.t, log.q, log.wrench, method="cubic")


def test_knot_noise_factor_is_that_of_the_trimmed_mean():
    # Monte Carlo: the spread of 10 %-trimmed means of 400 Gaussian samples
    from scipy.stats import trim_mean

    from surfid.wrench.bias import KNOT_NOISE_FACTOR, KNOT_TRIM

    x = np.random.default_rng(3).standard_normal((20000, 400))
    spread = trim_mean(x, KNOT_TRIM, axis=1).std() * math.sqrt(400)
    assert spread == pytest.approx(KNOT_NOISE_FACTOR, rel=0.02)


def test_drift_rate_from_the_knots():
    from surfid.wrench.bias import estimate_drift_rate

    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(5.0, 15.0, 400))
    sig = 0.03
    # a random walk of rate 0.05 N/sqrt(s) seen through knots with 0.03 N errors
    walk = np.cumsum(rng.normal(0.0, 0.05 * np.sqrt(np.diff(t, prepend=0.0)))[:, None]
                     * np.ones(3), axis=0) + rng.normal(0, sig, (400, 3))
    rate = estimate_drift_rate(t, walk, [sig] * 3, prior=0.2, prior_knots=2.0)
    assert rate == pytest.approx(0.05, rel=0.15)
    # a smooth drift plus the same knot noise: the noise is not read as drift (read as
    # drift, 1.5 sig^2 per knot over bridges of about 5 s would give 0.016 N/sqrt(s))
    smooth = 0.3 * np.sin(t / 300.0)[:, None] * np.ones(3) + rng.normal(0, sig, (400, 3))
    assert estimate_drift_rate(t, smooth, [sig] * 3, prior=0.2, prior_knots=0.0) < 0.006
    # too few knots: the prior
    assert estimate_drift_rate(t[:2], walk[:2], [sig] * 3, prior=0.2) == 0.2
