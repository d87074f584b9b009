"""Payload identification on synthetic logs built here from a hand-written gravity model.

The data do not come from surfid: the sensor pose is the independent reference
kinematics of ``tests/robot/reference.py``, the weight is ``m R^T (0, 0, -g)``
and the moment ``r x F`` is written out component by component.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from importlib import resources

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.calibration import (
    PAYLOAD_PARAMETERS,
    Resolution,
    calibrate_payload,
    fit_mount,
    fit_payload,
    select_quasi_static,
    thesis_payload,
)
from surfid.errors import CalibrationError
from surfid.io.records import ProbeLog
from surfid.robot import load_robot, robot_from_toml
from surfid.wrench.gravity import compensate_gravity
from tests.robot.reference import irb2000_sensor

D = math.pi / 180
MASS, COG, G = 7.0, np.array([0.0, 0.0, 0.139]), 9.81  # lab-setup.md (thesis)
NOISE_F, NOISE_M = 0.5, 0.02  # [N], [N·m]: the brief's JR3 noise at this range
FS = 200.0
RESET_Q = np.array([0, 0, 0, 0, 90 * D, 0])
ROBOT = load_robot("irb2000")


def cross_by_hand(r, f):
    """r x F, component by component (f may be (n, 3))."""
    return np.stack([
        r[1] * f[..., 2] - r[2] * f[..., 1],
        r[2] * f[..., 0] - r[0] * f[..., 2],
        r[0] * f[..., 1] - r[1] * f[..., 0],
    ], axis=-1)


def true_wrench(q, mass=MASS, cog=COG, mount=None, contact=None):
    """Wrench the sensor feels (gravity + optional contact) in S, moments about S."""
    out = np.empty((len(q), 6))
    cache = {}
    for i, qi in enumerate(q):
        key = qi.tobytes()
        if key not in cache:
            r = irb2000_sensor(qi)[:3, :3]
            if mount is not None:
                r = r @ mount  # the true sensor is the nominal one turned by `mount`
            f = mass * r.T @ np.array([0.0, 0.0, -G])
            cache[key] = np.r_[f, cross_by_hand(cog, f)]
        out[i] = cache[key]
    if contact is not None:
        out += contact
    return out


def sweep_joints(poses, hold=3.0, move=1.0):
    """Holds at each pose joined by smooth (cosine) moves; returns t, q."""
    parts = []
    prev = None
    for p in np.asarray(poses, dtype=float):
        if prev is not None:
            s = np.arange(int(move * FS)) / (move * FS)
            s = 0.5 - 0.5 * np.cos(np.pi * s)
            parts.append(prev + s[:, None] * (p - prev))
        parts.append(np.tile(p, (int(hold * FS), 1)))
        prev = p
    q = np.concatenate(parts)
    return np.arange(len(q)) / FS, q


def make_log(t, q, rng, *, drift=0.0, mount=None, contact=None, mass=MASS, cog=COG):
    """Reset-zeroed reading in S with white noise and a slow linear drift."""
    w = true_wrench(q, mass, cog, mount, contact) - true_wrench(RESET_Q[None], mass, cog, mount)
    w = w + rng.normal(size=w.shape) * np.r_[[NOISE_F] * 3, [NOISE_M] * 3]
    if drift:
        w = w + np.outer(t / t[-1], np.r_[drift, -drift, 0.5 * drift, 0.01, -0.01, 0.005])
    return ProbeLog(t=t, q=q, wrench=w, source="synthetic")


def q5_sweep_poses():
    poses = np.zeros((19, 6))
    poses[:, 4] = np.arange(-90, 91, 10) * D  # thesis 3.4: q5 from -90° to 90° in 10° steps
    return poses


def wide_poses(rng, n=25):
    lim = np.array([120, 50, 40, 160, 95, 180]) * D
    return rng.uniform(-1, 1, (n, 6)) * lim


# --------------------------------------------------------------------------
# acceptance


def test_thesis_q5_sweep_mass_and_cog_with_uncertainty(rng, capsys):
    t, q = sweep_joints(q5_sweep_poses())
    cal = calibrate_payload(ROBOT, make_log(t, q, rng, drift=0.3))
    fit = cal.fit
    with capsys.disabled():
        print(f"\n[q5 sweep] mass {fit.mass:.4f} ± {fit.mass_std:.4f} kg, cog "
              f"{np.round(fit.cog * 1e3, 3).tolist()} ± {np.round(fit.cog_std * 1e3, 3).tolist()}"
              f" mm; thesis method {cal.thesis.mass:.4f} kg, lever {cal.thesis.lever * 1e3:.2f}"
              f" mm; residual/noise {np.round(cal.residual_to_noise, 2).tolist()}; "
              f"{cal.selection.n_selected} samples, rank {fit.rank}, cond "
              f"{fit.condition_number:.2f}")
    assert fit.fully_observable
    assert fit.rank == 10
    assert abs(fit.mass - MASS) < 0.01 * MASS
    assert np.all(np.abs(fit.cog - COG) < 2e-3)
    assert np.all(np.isfinite(fit.cog_std)) and 0 < fit.mass_std < 0.05
    # the thesis' own method, side by side
    assert abs(cal.thesis.mass - MASS) < 0.01 * MASS
    assert abs(cal.thesis.lever - COG[2]) < 2e-3
    assert cal.thesis.n_poses == 19
    # residuals at the noise level; noise estimated right
    assert_allclose(cal.noise, [NOISE_F] * 3 + [NOISE_M] * 3, rtol=0.1)
    assert np.all(cal.residual_to_noise < 1.2)
    # the selection kept a few hundred samples per pose, in 19 stretches
    assert len(cal.selection.ranges) == 19
    assert cal.selection.n_selected > 19 * 300


def test_uncertainty_is_honest_without_drift(rng):
    t, q = sweep_joints(q5_sweep_poses(), hold=2.0)
    fit = calibrate_payload(ROBOT, make_log(t, q, rng)).fit
    assert abs(fit.mass - MASS) < 4 * fit.mass_std
    assert np.all(np.abs(fit.cog - COG) < 4 * fit.cog_std + 1e-9)
    assert_allclose(fit.bias, 0.0, atol=0.05)  # no bias beyond the reset convention
    assert fit.std_inflation == pytest.approx(1.0, abs=0.05)  # white noise


def test_compensation_over_wide_poses_and_contact_recovery(rng, capsys):
    poses = wide_poses(rng)
    t, q = sweep_joints(poses, hold=2.0)
    # a contact in the middle of the hold at pose 12: 4 N back along the tool at the tip
    f_c = np.array([0.5, -0.8, -4.0])
    tip = np.array([0.0, 0.0, ROBOT.tool.free_length])
    contact = np.zeros((len(t), 6))
    t12 = 12 * 3.0
    in_contact = (t > t12 + 0.5) & (t < t12 + 1.5)
    contact[in_contact] = np.r_[f_c, cross_by_hand(tip, f_c)]
    log = make_log(t, q, rng, contact=contact)
    cal = calibrate_payload(ROBOT, log)
    fit = cal.fit
    assert cal.selection.n_contact >= 0.9 * np.count_nonzero(in_contact)
    assert not np.any(cal.selection.mask & in_contact)  # no contact sample used
    comp = compensate_gravity(ROBOT, log.q, log.wrench, fit.payload(), fit.bias)
    # free air, in every pose: residual |F| (per-pose median) far below 3 x noise,
    # and per channel at the noise level
    free = cal.selection.mask
    holds = [(t >= 3 * i) & (t < 3 * i + 2) & free for i in range(len(poses))]
    per_pose = [np.linalg.norm(np.median(comp[h, :3], axis=0)) for h in holds if h.sum() > 50]
    assert len(per_pose) == len(poses)  # free air before and after the contact too
    rms = np.sqrt(np.mean(comp[free] ** 2, axis=0))
    with capsys.disabled():
        print(f"\n[wide poses] mass {fit.mass:.4f} kg, cog {np.round(fit.cog * 1e3, 3).tolist()}"
              f" mm; max per-pose |F| residual {max(per_pose):.3f} N; residual RMS "
              f"{np.round(rms, 3).tolist()}")
    assert max(per_pose) < 3 * NOISE_F
    assert np.all(rms[:3] < 1.2 * NOISE_F) and np.all(rms[3:] < 1.2 * NOISE_M)
    # the known contact comes back within the noise
    got = compensate_gravity(ROBOT, log.q[in_contact], log.wrench[in_contact],
                             fit.payload(), fit.bias)
    err = got[:, :3] - f_c
    with capsys.disabled():
        print(f"[contact] recovered {np.round(got[:, :3].mean(axis=0), 3).tolist()} N "
              f"(true {f_c.tolist()}), per-sample error RMS "
              f"{np.round(np.sqrt(np.mean(err**2, axis=0)), 3).tolist()} N")
    assert np.all(np.abs(err.mean(axis=0)) < NOISE_F / 5)
    assert np.all(np.sqrt(np.mean(err**2, axis=0)) < 1.2 * NOISE_F)


def test_two_poses_only_cog_unobservable(rng):
    poses = np.zeros((2, 6))
    poses[1, 4] = 90 * D
    t, q = sweep_joints(poses)
    cal = calibrate_payload(ROBOT, make_log(t, q, rng))
    fit = cal.fit
    # two gravity directions: the mass is determined, the COG is not
    assert abs(fit.mass - MASS) < 0.01 * MASS
    assert np.all(np.isnan(fit.cog)) and np.all(np.isnan(fit.cog_std))
    assert {"cog_x", "cog_y", "cog_z"} <= set(fit.unobservable_names())
    assert "mass" not in fit.unobservable_names()
    assert fit.rank == 9
    reason = next(u for u in fit.unobservable if u.parameter == "mc_z").reason
    assert "two directions" in reason
    with pytest.raises(CalibrationError, match="cog_x, cog_y, cog_z unobservable"):
        fit.to_toml()
    with pytest.raises(CalibrationError, match="not determined"):
        fit.payload()
    d = fit.to_dict()
    assert d["cog_m"] == [None, None, None]
    json.dumps(cal.to_dict(), allow_nan=False)


def test_wrist_yaw_alone_mass_and_cog_unobservable(rng):
    poses = np.zeros((12, 6))
    poses[:, 4] = 90 * D  # tool vertical (the reset pose) ...
    poses[:, 5] = np.arange(-180, 180, 30) * D  # ... turned about the tool axis only
    t, q = sweep_joints(poses, hold=2.0)
    cal = calibrate_payload(ROBOT, make_log(t, q, rng))
    fit = cal.fit
    assert math.isnan(fit.mass) and np.all(np.isnan(fit.cog))
    names = set(fit.unobservable_names())
    assert {"mass", "cog_x", "cog_y", "cog_z", "f0_z", "t0_x", "t0_y"} == names
    u = {x.parameter: x for x in fit.unobservable}
    assert "single direction" in u["mass"].reason
    assert u["mass"].confounded_with == ("f0_z",)
    assert u["mc_z"].confounded_with == ()  # never excited: gravity along z_S
    # f0_x, f0_y, t0_z are still determined (zero: no bias)
    i = [PAYLOAD_PARAMETERS.index(n) for n in ("f0_x", "f0_y", "t0_z")]
    assert_allclose(fit.values[i], 0.0, atol=0.05)
    # the thesis' method cannot either (gravity is along z_S: eqs. 5-6 degenerate)
    assert math.isnan(cal.thesis.mass) and math.isnan(cal.thesis.lever)


def test_q5_sweep_is_not_degenerate_for_the_ten_unknowns():
    # Null-space check of the brief's worry: gravity turns in one plane of S on a
    # q5 sweep, but (m c) x g_S still changes with the pose in all three axes,
    # so m, m c, f0 and tau0 are all determined (rank 10, well conditioned).
    q = q5_sweep_poses()
    w = true_wrench(q) - true_wrench(RESET_Q[None])
    fit = fit_payload(ROBOT, q, w, channel_sigma=[0.5] * 3 + [0.02] * 3)
    assert fit.rank == 10 and fit.condition_number < 10
    assert_allclose(fit.mass, MASS, rtol=1e-9)
    assert_allclose(fit.cog, COG, atol=1e-9)
    assert_allclose(fit.force_offset, [0, 0, -MASS * G], atol=1e-9)  # minus the reset force
    assert_allclose(fit.bias, 0.0, atol=1e-9)
    # ... but a sensor-mount rotation is not: the response along the plane's normal
    # (1, 1, 0)/sqrt2 of S is never excited
    mf = fit_mount(ROBOT, q, w)
    assert not mf.determined and mf.rank == 9
    assert {u.parameter for u in mf.unobservable} == {"A_xx", "A_xy", "A_yx", "A_yy",
                                                       "A_zx", "A_zy"}
    assert "plane through the origin" in mf.unobservable[0].reason
    assert "(+0.71, +0.71, +0.00)" in mf.unobservable[0].reason.replace("-", "+")
    assert np.all(np.isnan(mf.rotation))


def test_mount_rotation_recovered_on_rich_poses(rng):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    angle = 1.0 * D
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    e = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k  # Rodrigues
    t, q = sweep_joints(wide_poses(rng, 15), hold=1.5)
    cal = calibrate_payload(ROBOT, make_log(t, q, rng, mount=e), mount=True)
    mf = cal.mount
    assert mf.determined
    assert_allclose(mf.rotation_vector, axis * angle, atol=0.05 * D)
    assert mf.mass == pytest.approx(MASS, rel=0.005)
    # the 10-unknown fit shows the misfit: residuals well above the noise
    assert np.max(cal.residual_to_noise[:3]) > 1.5
    json.dumps(cal.to_dict(), allow_nan=False)


def test_thesis_method_on_exact_readings():
    q = q5_sweep_poses()
    w = true_wrench(q) - true_wrench(RESET_Q[None])
    th = thesis_payload(ROBOT, q, w)
    assert th.mass == pytest.approx(MASS, rel=1e-9)
    assert th.mass_eq5 == pytest.approx(MASS, rel=1e-9)
    assert th.mass_eq6 == pytest.approx(MASS, rel=1e-9)
    assert th.lever == pytest.approx(COG[2], rel=1e-9)
    assert_allclose(th.alpha, q[:, 4], atol=1e-12)  # alpha is q5 on the sweep
    # eq. 5 is not used at ±90° (cos = 0), eq. 6 not at +90° (the reset pose)
    assert np.isnan(th.mass_per_pose_eq5[[0, -1]]).all()
    assert np.isnan(th.mass_per_pose_eq6[-1])


def test_selection_counts_and_ranges(rng):
    poses = q5_sweep_poses()[::6]  # -90, -30, 30, 90
    t, q = sweep_joints(poses, hold=2.0)
    log = make_log(t, q, rng)
    w = np.array(log.wrench)
    w[200:210] = np.nan  # 1.00-1.05 s, inside the first hold
    sel = select_quasi_static(ROBOT, t, q, w)
    assert sel.n_invalid == 10
    assert sel.n_total == len(t)
    assert sel.n_invalid + sel.n_moving + sel.n_contact + sel.n_edges + sel.n_selected == len(t)
    assert len(sel.ranges) == 5  # the NaN block splits the first hold
    for _, a, b in sel.ranges:  # inside the holds (3 s period: 2 s hold, 1 s move)
        assert (a % 3.0) >= 0.0 and (b % 3.0) <= 2.0
    assert not np.any(sel.mask[200:210])
    d = sel.to_dict()
    assert d["n_selected"] == sel.n_selected and len(d["ranges"]) == 5


def test_robust_refit_rejects_contacts_without_nominal_test(rng):
    t, q = sweep_joints(q5_sweep_poses(), hold=2.0)
    contact = np.zeros((len(t), 6))
    bump = (t > 10.2) & (t < 10.8)
    contact[bump, 2] = -6.0
    cal = calibrate_payload(ROBOT, make_log(t, q, rng, contact=contact), contact_force=None)
    assert cal.selection.n_contact == 0
    assert not np.any(cal.selection.mask & bump)
    assert cal.selection.n_outliers >= 0.8 * np.count_nonzero(bump)
    assert abs(cal.fit.mass - MASS) < 0.01 * MASS
    assert np.all(np.abs(cal.fit.cog - COG) < 2e-3)


def test_several_runs_and_too_few_samples(rng):
    poses = q5_sweep_poses()
    t1, q1 = sweep_joints(poses[:10], hold=2.0)
    t2, q2 = sweep_joints(poses[9:], hold=2.0)
    cal = calibrate_payload(ROBOT, [make_log(t1, q1, rng), make_log(t2, q2, rng)])
    assert {r for r, _, _ in cal.selection.ranges} == {0, 1}
    assert abs(cal.fit.mass - MASS) < 0.01 * MASS
    t, q = sweep_joints(poses[:3], hold=0.2, move=1.0)
    with pytest.raises(CalibrationError, match=r"only \d+ quasi-static free-air samples"):
        calibrate_payload(ROBOT, make_log(t, q, rng))


def test_toml_section_is_compatible_with_the_robot_file(rng):
    t, q = sweep_joints(q5_sweep_poses(), hold=1.5)
    cal = calibrate_payload(ROBOT, make_log(t, q, rng))
    text = cal.to_toml()
    section = tomllib.loads(text)["payload"]
    assert set(section) == {"mass_kg", "cog_mm", "gravity_m_s2"}
    assert section["mass_kg"] == pytest.approx(MASS, rel=0.01)
    assert_allclose(section["cog_mm"], COG * 1e3, atol=2.0)
    # replace the bundled file's [payload] with it: the loader accepts the result
    bundled = (resources.files("surfid.robot") / "data" / "irb2000.toml").read_text("utf-8")
    lines = bundled.splitlines()
    start = lines.index("[payload]")
    stop = next((i for i in range(start + 1, len(lines)) if re.match(r"\[\w", lines[i])),
                len(lines))
    merged = "\n".join(lines[:start] + text.splitlines() + lines[stop:])
    robot = robot_from_toml(merged, "merged")
    assert robot.payload.mass == pytest.approx(section["mass_kg"])
    assert_allclose(robot.payload.cog, np.array(section["cog_mm"]) * 1e-3)


def test_barely_excited_parameters_are_refused_with_their_standard_error(rng):
    poses = np.zeros((6, 6))
    poses[:, 4] = np.arange(80, 91, 2) * D  # q5 over 10° only, near the reset pose
    t, q = sweep_joints(poses, hold=2.0)
    log = make_log(t, q, rng)
    fit = calibrate_payload(ROBOT, log).fit
    assert fit.rank == 10  # not rank deficient: noise decides
    assert np.isnan(fit.cog[:2]).all() and np.isfinite(fit.cog[2])
    assert np.all(fit.cog_std[:2] > 2e-3)  # finite, and above the 2 mm resolution
    assert {"cog_x", "cog_y"} <= set(fit.unobservable_names())
    u = next(x for x in fit.unobservable if x.parameter in ("mc_x", "cog_x"))
    assert re.search(r"standard error \d\.\d+ mm exceeds the resolution 2 mm", u.reason)
    assert re.search(r"gravity directions in S stay within \d+\.\d° of their mean", u.reason)
    # a coarser resolution accepts them; a 30° sweep needs no such help
    coarse = calibrate_payload(ROBOT, log, resolution=Resolution(cog=10e-3)).fit
    assert coarse.fully_observable
    poses[:, 4] = np.arange(60, 91, 6) * D
    t, q = sweep_joints(poses, hold=2.0)
    fit = calibrate_payload(ROBOT, make_log(t, q, rng)).fit
    assert fit.fully_observable
    assert np.all(np.abs(fit.cog - COG) < 2e-3)


def test_payload_far_from_the_nominal_one_is_still_identified(rng):
    # a new tool: 7.4 kg, COG off axis; the robot file still says 7.0 kg on z_S
    cog = np.array([0.004, -0.003, 0.150])
    t, q = sweep_joints(wide_poses(rng, 12), hold=2.0)
    cal = calibrate_payload(ROBOT, make_log(t, q, rng, mass=7.4, cog=cog))
    fit = cal.fit
    assert abs(fit.mass - 7.4) < 0.01 * 7.4
    assert np.all(np.abs(fit.cog - cog) < 2e-3)
    assert cal.selection.n_contact == 0  # nothing left judged "in contact"
    assert any("re-admitted" in m or "skipped" in m for m in cal.selection.messages)
