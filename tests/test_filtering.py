"""Zero-phase low-pass: no lag on steps and sinusoids, gaps and invalid samples."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.wrench.filtering import DEFAULT_CUTOFF_HZ, lowpass, lowpass_wrench, stretches

FS = 200.0  # controller rate, lab-setup.md (5 ms)


def _t(n, fs=FS):
    return np.arange(n) / fs


def _half_crossing(t, y, lo, hi):
    """Time where y first crosses (lo + hi)/2, linearly interpolated."""
    half = 0.5 * (lo + hi)
    i = int(np.flatnonzero(y >= half)[0])
    return t[i - 1] + (half - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1])


def test_step_half_crossing_stays_at_the_step_time():
    t = _t(2000)
    t_step = 5.0 - 0.5 / FS  # halfway between two samples, where the step is
    y = np.where(t > t_step, 4.0, 0.0)
    out = lowpass(t, y)
    assert _half_crossing(t, out, 0.0, 4.0) == pytest.approx(t_step, abs=1e-3)
    # a causal Butterworth would be late by its group delay (tens of ms)
    from scipy.signal import butter, sosfilt

    causal = sosfilt(butter(4, DEFAULT_CUTOFF_HZ, fs=FS, output="sos"), y)
    assert _half_crossing(t, causal, 0.0, 4.0) - t_step > 0.03


@pytest.mark.parametrize("freq", [0.5, 1.0, 2.0])
def test_sinusoid_below_cutoff_has_no_delay(freq):
    t = _t(4000)
    y = np.sin(2 * np.pi * freq * t)
    out = lowpass(t, y)[400:-400]
    ref = y[400:-400]
    # the phase of the filtered signal against the input, by projection
    c = np.exp(-2j * np.pi * freq * t[400:-400])
    phase = np.angle(np.sum(out * c) / np.sum(ref * c))
    assert abs(phase) < 1e-6
    gain = np.std(out) / np.std(ref)
    assert gain == pytest.approx(1.0, abs=0.01)  # |H|² of order 4 at f/fc <= 0.4


def test_noise_is_reduced_roughly_by_the_bandwidth_ratio(rng):
    t = _t(20000)
    y = rng.normal(0.0, 0.5, t.size)
    out = lowpass(t, y)
    # white noise over 100 Hz, kept up to about 5 Hz: std drops to ~sqrt(5/100) ≈ 0.22
    assert 0.15 < np.std(out) / np.std(y) < 0.3


def test_wrench_columns_are_filtered_independently():
    t = _t(1000)
    w = np.zeros((1000, 6))
    w[:, 2] = np.sin(2 * np.pi * t)
    w[:, 4] = 3.0
    out = lowpass_wrench(t, w)
    assert_allclose(out[:, 4], 3.0, atol=1e-9)
    assert_allclose(out[:, [0, 1, 3, 5]], 0.0, atol=1e-12)
    assert out.shape == (1000, 6)


def test_nan_rows_are_not_fed_to_the_filter_and_stay_invalid():
    t = _t(1000)
    y = np.ones((1000, 6))
    y[500] = np.nan
    out = lowpass(t, y)
    assert np.all(np.isnan(out[500]))
    assert_allclose(np.delete(out, 500, axis=0), 1.0, atol=1e-9)


def test_invalid_mask_and_time_gaps_split_the_signal():
    t = np.r_[_t(400), 10.0 + _t(400)]  # a 8 s gap (lost samples)
    y = np.r_[np.zeros(400), np.full(400, 5.0)]
    out = lowpass(t, y)
    # filtered separately: the jump across the gap does not bleed into either side
    assert_allclose(out[:400], 0.0, atol=1e-9)
    assert_allclose(out[400:], 5.0, atol=1e-9)
    valid = np.ones(800, bool)
    valid[100:110] = False
    out = lowpass(t, y, valid=valid)
    assert np.all(np.isnan(out[100:110]))
    assert stretches(t, valid) == [(0, 100), (110, 400), (400, 800)]


def test_short_stretches_are_handled():
    t = _t(10)
    y = np.arange(10.0)
    valid = np.array([1, 0, 1, 1, 1, 0, 1, 1, 1, 1], bool)
    out = lowpass(t, y, valid=valid)
    assert out[0] == 0.0  # single sample: unchanged
    assert np.all(np.isfinite(out[valid]))


def test_errors_name_the_parameter():
    t = _t(100)
    with pytest.raises(ValueError, match="cutoff: expected below the Nyquist frequency 100 Hz"):
        lowpass(t, np.zeros(100), cutoff=150.0)
    with pytest.raises(ValueError, match="cutoff: expected a positive frequency"):
        lowpass(t, np.zeros(100), cutoff=0.0)
    with pytest.raises(ValueError, match=r"x: expected shape \(100,\) or \(100, k\)"):
        lowpass(t, np.zeros(99))
    with pytest.raises(ValueError, match="order: expected a positive integer"):
        lowpass(t, np.zeros(100), order=0)
    with pytest.raises(ValueError, match=r"wrench: expected shape \(n, 6\)"):
        lowpass_wrench(t, np.zeros(6))
