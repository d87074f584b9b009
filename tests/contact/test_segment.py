"""Contact segmentation: hysteresis, trimming, invalid samples, against a loop reference."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from surfid.contact import (
    DEFAULT_ENTER_FORCE,
    DEFAULT_EXIT_FORCE,
    ContactSegment,
    SegmentParams,
    filtered_contact_wrench,
    hysteresis,
    segment_contacts,
)

DT = 0.005  # lab-setup.md: controller sample time 5 ms

# strategies -------------------------------------------------------------------
force_values = st.lists(
    st.sampled_from([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 4.0, np.nan]), min_size=1, max_size=80
)


def reference_hysteresis(force, enter, exit_, ok, breaks):
    """Per-sample state machine, written independently of surfid (test reference)."""
    state = False
    out = []
    for f, good, brk in zip(force, ok, breaks, strict=True):
        if brk:
            state = False
        if not good or not np.isfinite(f):
            state = False
        elif f >= enter:
            state = True
        elif f <= exit_:
            state = False
        out.append(state)
    return np.array(out, bool)


def wrench_from_force(normal_force):
    w = np.zeros((len(normal_force), 6))
    w[:, 2] = -np.asarray(normal_force, float)  # contact pushes back: negative fz
    return w


def profile(n=800, on=100, off=600, level=4.0, ramp=10):
    """Normal force [N]: free air, a linear ramp up to ``level``, a hold, a ramp down."""
    f = np.zeros(n)
    f[on : on + ramp] = np.linspace(0.0, level, ramp, endpoint=False)
    f[on + ramp : off] = level
    f[off : off + ramp] = np.linspace(level, 0.0, ramp, endpoint=False)
    return np.arange(n) * DT, f


# defaults ---------------------------------------------------------------------


def test_defaults_follow_the_thesis_working_range():
    # thesis: F_ref = -4 N, reorientation only while 2 N < -Fz < 8 N
    assert DEFAULT_ENTER_FORCE == 2.0
    assert DEFAULT_EXIT_FORCE == 1.0
    p = SegmentParams()
    assert p.exit_force < p.enter_force < 4.0


# hysteresis -------------------------------------------------------------------


@given(force_values, st.lists(st.booleans(), min_size=80, max_size=80),
       st.lists(st.booleans(), min_size=80, max_size=80))
def test_hysteresis_matches_loop_reference(force, ok, breaks):
    f = np.array(force)
    ok = np.array(ok[: f.size])
    breaks = np.array(breaks[: f.size])
    got = hysteresis(f, 2.0, 1.0, ok=ok, breaks=breaks)
    assert_allclose(got, reference_hysteresis(f, 2.0, 1.0, ok, breaks | (np.arange(f.size) == 0)))


def test_hysteresis_holds_between_thresholds():
    f = [0.0, 1.5, 2.0, 1.5, 1.01, 1.0, 1.5, 1.99, 2.0]
    assert hysteresis(f, 2.0, 1.0).tolist() == [
        False, False, True, True, True, False, False, False, True
    ]


# segments ---------------------------------------------------------------------


def test_single_contact_bounds_and_trimming():
    t, f = profile()
    seg = segment_contacts(t, wrench_from_force(f))
    assert len(seg.segments) == 1
    s = seg.segments[0]
    # the ramp reaches 2 N at sample on + ramp/2 and falls to 1 N at off + 3/4 ramp
    assert s.start == 105
    assert s.stop == 608
    assert s.touchdown and s.liftoff
    assert_allclose([s.t_start, s.t_stop], [t[105], t[607]])
    # settle 0.3 s = 60 samples after entry, tail 0.1 s = 20 samples before exit
    assert s.used_start == 165
    assert s.used_stop == 588
    assert_allclose(s.median_force, 4.0)
    assert seg.used.sum() == s.n_used == 588 - 165
    assert seg.in_contact[105:608].all() and not seg.in_contact[:105].any()


def test_noise_does_not_chatter(rng):
    # thesis: about +-0.7 N of noise around 4 N after filtering; free-air noise is zero mean
    t, f = profile(n=2000, on=200, off=1700)
    noise = 0.25 * rng.standard_normal(f.size)
    f_noisy = f + noise
    f_noisy[900:910] = 1.4  # a dip well below the entry threshold does not end the contact
    seg = segment_contacts(t, wrench_from_force(f_noisy))
    assert len(seg.segments) == 1
    assert seg.segments[0].start in range(200, 211)


def test_spike_shorter_than_min_duration_is_rejected():
    t = np.arange(600) * DT
    f = np.zeros(600)
    f[100:120] = 5.0  # 0.1 s
    f[300:500] = 4.0
    seg = segment_contacts(t, wrench_from_force(f))
    assert seg.n_rejected_short == 1
    assert [s.start for s in seg.segments] == [300]
    assert not seg.used[100:120].any()
    assert seg.in_contact[100:120].all()


def test_invalid_samples_never_inside_a_segment():
    t, f = profile()
    valid = np.ones(f.size, bool)
    valid[300:305] = False
    seg = segment_contacts(t, wrench_from_force(f), valid=valid)
    assert len(seg.segments) == 2
    first, second = seg.segments
    assert first.stop == 300 and second.start == 305
    # only real touch-downs and lift-offs are trimmed by time
    assert first.touchdown and not first.liftoff
    assert not second.touchdown and second.liftoff
    assert first.used_stop == 300 and second.used_start == 305
    assert not (seg.in_contact & ~valid).any()
    assert not (seg.used & ~valid).any()


def test_nan_force_counts_as_invalid():
    t, f = profile()
    f[400] = np.nan
    seg = segment_contacts(t, wrench_from_force(f))
    assert len(seg.segments) == 2
    assert not seg.used[400] and not seg.in_contact[400]


def test_time_gap_ends_a_contact():
    t, f = profile()
    t = t.copy()
    t[350:] += 1.0  # a 1 s hole in the log
    seg = segment_contacts(t, wrench_from_force(f))
    assert [(s.start, s.stop) for s in seg.segments] == [(105, 350), (350, 608)]
    assert not seg.segments[1].touchdown
    assert_allclose(seg.params.max_gap, 2.5 * DT)


def test_band_extends_a_long_impact_transient():
    t = np.arange(1000) * DT
    f = np.zeros(1000)
    k = np.arange(800)
    f[100:900] = 4.0 + 6.0 * np.exp(-k * DT / 0.2)  # 10 N overshoot decaying with 0.2 s
    # default: the 0.3 s settle time (60 samples) already brings it inside the band
    assert segment_contacts(t, wrench_from_force(f)).segments[0].used_start == 160
    # a shorter settle time alone keeps part of the transient ...
    seg = segment_contacts(t, wrench_from_force(f), settle_band=None, settle_time=0.1)
    assert seg.segments[0].used_start == 120
    # ... the band drops it until the force is within 1.5 N of the median
    # (6 exp(-x / 0.2 s) <= 1.5 N from x = 0.2 ln 4 = 0.277 s, sample 155.5)
    s = segment_contacts(t, wrench_from_force(f), settle_time=0.1).segments[0]
    assert s.used_start in range(150, 160)
    assert abs(f[s.used_start] - s.median_force) <= 1.5 < abs(f[s.used_start - 1] - s.median_force)


def test_contact_trimmed_to_nothing_is_rejected():
    t = np.arange(600) * DT
    f = np.zeros(600)
    f[100:180] = 4.0  # 0.4 s: longer than min_duration, shorter than settle + tail
    seg = segment_contacts(t, wrench_from_force(f))
    assert seg.segments == ()
    assert seg.n_rejected_empty == 1


def test_contact_from_the_first_sample_is_not_settled():
    t = np.arange(300) * DT
    seg = segment_contacts(t, wrench_from_force(np.full(300, 4.0)))
    (s,) = seg.segments
    assert (s.start, s.stop, s.used_start, s.used_stop) == (0, 300, 0, 300)
    assert not s.touchdown and not s.liftoff


@given(st.lists(st.floats(-1.0, 6.0), min_size=2, max_size=300),
       st.lists(st.booleans(), min_size=300, max_size=300))
def test_segmentation_invariants(force, valid):
    f = np.array(force)
    valid = np.array(valid[: f.size])
    t = np.arange(f.size) * DT
    seg = segment_contacts(t, wrench_from_force(f), valid=valid, min_duration=0.02,
                           settle_time=0.01, tail_time=0.01)
    assert not (seg.used & ~seg.in_contact).any()
    assert not (seg.in_contact & ~valid).any()
    stops = -1
    for s in seg.segments:
        assert s.start >= stops
        stops = s.stop
        assert seg.in_contact[s.start : s.stop].all()
        assert seg.used[s.used_start : s.used_stop].all()
        assert (f[s.start : s.stop] > 1.0).all()
    assert seg.used.sum() == sum(s.n_used for s in seg.segments)


# report, errors ---------------------------------------------------------------


def test_to_dict_is_json_ready():
    t, f = profile()
    d = segment_contacts(t, wrench_from_force(f)).to_dict()
    text = json.dumps(d)
    assert d["params"]["enter_force_N"] == 2.0 and d["params"]["exit_force_N"] == 1.0
    assert d["n_segments"] == 1 and d["segments"][0]["used_start"] == 165
    assert "settle_time_s" in text


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"enter_force": 1.0, "exit_force": 1.0}, "exit_force: expected below enter_force"),
        ({"settle_time": -1.0}, "settle_time: expected a finite value >= 0"),
        ({"settle_band": 0.0}, "settle_band: expected a finite value > 0 or None"),
        ({"max_gap": np.inf}, "max_gap: expected a finite value > 0 or None"),
    ],
)
def test_bad_parameters_raise(kwargs, match):
    t, f = profile()
    with pytest.raises(ValueError, match=match):
        segment_contacts(t, wrench_from_force(f), **kwargs)


def test_bad_shapes_raise():
    t, f = profile()
    with pytest.raises(ValueError, match=r"wrench: expected shape \(800, 6\), got \(799, 6\)"):
        segment_contacts(t, wrench_from_force(f)[:-1])
    with pytest.raises(ValueError, match=r"valid: expected shape \(800,\), got \(3,\)"):
        segment_contacts(t, wrench_from_force(f), valid=[True, True, True])
    with pytest.raises(ValueError, match=r"t: expected shape \(n,\)"):
        segment_contacts(t[:, None], wrench_from_force(f))


def test_contact_segment_validates_ranges():
    with pytest.raises(ValueError, match="used_start, used_stop: expected a non-empty range"):
        ContactSegment(start=0, stop=10, t_start=0.0, t_stop=0.045, used_start=5,
                       used_stop=5, median_force=4.0)


# on a log: gravity compensation + zero-phase filtering -------------------------


def test_filtered_contact_wrench_recovers_contact_without_lag(robot, rng):
    from surfid.io.records import ProbeLog
    from surfid.wrench.gravity import gravity_wrench, reset_wrench

    n = 1200
    t = np.arange(n) * DT
    sway = np.radians(5) * np.sin(t)[:, None] * [1, 0, 0, 1, 1, 0]
    q = np.radians([0, 10, -5, 90, 80, 0]) + sway
    contact = np.zeros((n, 6))
    contact[400:900, 2] = -4.0  # a step: the filtered step must cross 2 N at the step
    raw = contact + gravity_wrench(robot, q) - reset_wrench(robot)
    raw += rng.normal(0.0, 0.3, raw.shape)
    valid = np.ones(n, bool)
    valid[1000:1003] = False
    raw[1000:1003] = np.nan
    log = ProbeLog(t=t, q=q, wrench=raw, valid=valid)
    w = filtered_contact_wrench(robot, log)
    assert np.isnan(w[1000:1003]).all()
    assert_allclose(w[500:800, 2], -4.0, atol=0.3)
    assert_allclose(w[50:350, :3], 0.0, atol=0.3)
    seg = segment_contacts(t, w, valid=log.valid)
    (s,) = seg.segments
    assert abs(s.start - 400) <= 2  # zero phase: no delay of the touch-down
    assert abs(s.stop - 900) <= 8   # exits at 1 N: a quarter of the step, a few samples late
