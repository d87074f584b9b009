"""Closed-loop sessions: the thesis' force behaviour, determinism, the outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from surfid.io import read_log, write_log
from surfid.robot import forward_kinematics
from surfid.sim import (
    SensorNoise,
    circle_trajectory,
    hold_trajectory,
    load_scene,
    simulate_payload_sweep,
    simulate_probing,
)
from surfid.wrench.gravity import compensate_gravity


@pytest.fixture(scope="module")
def cylinder_runs(robot):
    """Half of the thesis cylinder circle at 1x (40 s) and 2x (20 s), started on contact.

    The thesis' 80 s circle (Figure 30) and its double speed (Figure 31), cut
    to the half that rides up and over the cylinder and reached with a 20 mm/s
    guarded approach instead of the 28 s PI search, to keep the suite fast.
    """
    scene = load_scene("cylinder", robot)
    out = {}
    for speed in (1.0, 2.0):
        traj = circle_trajectory(robot, speed=speed, turns=0.5, wait_for_contact=True,
                                 approach_speed=0.02)
        out[speed] = simulate_probing(robot, scene, traj, rng=11)
    return out


def _moving_contact(res):
    """Samples in contact after the first second of contact, while the circle runs."""
    tr = res.truth
    first = tr.t[tr.in_contact][0]
    v = np.linalg.norm(np.gradient(tr.tip, tr.t, axis=0), axis=1)
    return tr.in_contact & (tr.t > first + 1.0) & (v > 1e-3)


def test_contact_held_at_minus_4_newton(robot, cylinder_runs):
    # thesis 6.2, Figure 30: F_ref = -4 N held with the variable-K controller
    res = cylinder_runs[1.0]
    sel = _moving_contact(res)
    assert sel.sum() > 0.9 * 40 / 0.005  # in contact for (nearly) the whole half circle
    fz_true = res.truth.contact_wrench[sel, 2]
    assert fz_true.mean() == pytest.approx(-4.0, abs=0.3)
    assert np.abs(fz_true + 4.0).max() < 2.0
    # what the lab would see: the gravity-compensated reading, noise and drift
    fz = compensate_gravity(robot, res.log.q[sel], res.log.wrench[sel])[:, 2]
    assert fz.mean() == pytest.approx(-4.0, abs=0.6)
    assert 0.7 < fz.std() < 1.6  # the thesis' "very big" noise on top of the error


def test_force_error_grows_with_speed(cylinder_runs):
    # thesis Figures 30-31: double speed, larger force error
    err = {}
    for speed, res in cylinder_runs.items():
        sel = _moving_contact(res)
        e = res.truth.contact_wrench[sel, 2] + 4.0
        err[speed] = float(np.sqrt(np.mean(e**2)))
    assert err[2.0] > 1.4 * err[1.0]


def test_reorients_normal_to_the_cylinder(robot, cylinder_runs):
    res = cylinder_runs[1.0]
    sel = _moving_contact(res)
    z = forward_kinematics(robot, res.log.q[sel], "sensor")[:, :3, 2]
    angle = np.degrees(np.arccos(np.clip(-(z * res.truth.normal[sel]).sum(1), -1, 1)))
    # the tool follows the turning normal (up to 22 deg) to within the friction
    # angle (atan 0.1 = 5.7 deg: it aligns with the resultant) plus its lag
    tilt = np.degrees(np.arccos(np.clip(-res.truth.normal[sel, 1], -1, 1)))
    assert tilt.max() > 15.0
    assert np.median(angle) < 11.0 and np.percentile(angle, 95) < 14.0
    assert np.median(angle) < 0.6 * tilt.max()


def test_truth_is_consistent(robot, cylinder_runs):
    res = cylinder_runs[2.0]
    tr = res.truth
    ic = tr.in_contact
    scene = tr.scene
    # true points lie on the true surface, normals are the surface's
    np.testing.assert_allclose(scene.surfaces[0].primitive.signed_distance(tr.point[ic]), 0.0,
                               atol=1e-12)
    np.testing.assert_allclose(scene.surfaces[0].primitive.normal_at(tr.point[ic]),
                               tr.normal[ic], atol=1e-9)
    # the tip-ball centre sits one radius (less the penetration) off the surface
    gap = np.einsum("ij,ij->i", tr.tip[ic] - tr.point[ic], tr.normal[ic])
    pen = tr.normal_force[ic] / scene.surfaces[0].stiffness
    np.testing.assert_allclose(gap, robot.tool.tip_radius - pen, atol=1e-9)
    # the spring compression is the TCP of forward kinematics at that compression
    tcp = forward_kinematics(robot, res.log.q[ic], "tcp", compression=tr.compression[ic])
    np.testing.assert_allclose(tcp[:, :3, 3], tr.tip[ic], atol=2e-5)  # log q is rounded
    # Fz balances the spring: k c = -(contact force . z_S)
    np.testing.assert_allclose(robot.tool.spring_constant * tr.compression[ic],
                               -tr.contact_wrench[ic, 2], rtol=1e-6)
    # the 1 kHz signal holds the 200 Hz log
    np.testing.assert_array_equal(res.force_wrench[::5][: res.log.n], res.log.wrench)
    assert len(tr.intervals) == 1 and tr.intervals[0].surfaces == (0,)


def _short(robot, seed, noise=None):
    """8 s on a board 5 mm in front of the tool: search, touch, reorient."""
    from surfid.fit.primitives import Plane
    from surfid.sim import Scene, SceneSurface

    start = forward_kinematics(robot, np.radians([0, 0, 0, 90, 90, 0]), "tcp")[:3, 3]
    n = -np.array([0.2, 1.0, 0.1]) / np.linalg.norm([0.2, 1.0, 0.1])
    scene = Scene(name="board", surfaces=(SceneSurface(
        name="board", primitive=Plane.from_point_normal(start + np.array([0, 0.005, 0]), n)),))
    return simulate_probing(robot, scene, hold_trajectory(robot, duration=6.0), rng=seed,
                            noise=noise, duration=8.0)


def test_determinism_byte_identical(robot, tmp_path):
    a, b, c = _short(robot, 5), _short(robot, 5), _short(robot, 6)
    for fmt, ext in (("exc", ".txt"), ("mat", ".mat"), ("plog", ".plog")):
        files = []
        for name, res in (("a", a), ("b", b), ("c", c)):
            p = tmp_path / f"{name}{ext}"
            kw = {"force_t": res.force_t, "force_raw": res.force_wrench} if fmt == "plog" else {}
            write_log(res.log, p, robot, format=fmt, **kw)
            files.append(p.read_bytes())
        assert files[0] == files[1]
        assert files[0] != files[2]
    a.write_truth(tmp_path / "a.json")
    b.write_truth(tmp_path / "b.json")
    assert (tmp_path / "a.json").read_bytes() == (tmp_path / "b.json").read_bytes()


def test_written_logs_read_back(robot, tmp_path):
    res = _short(robot, 5)
    for fmt, ext in (("exc", ".txt"), ("mat", ".mat"), ("plog", ".plog")):
        p = tmp_path / f"log{ext}"
        kw = {"force_t": res.force_t, "force_raw": res.force_wrench} if fmt == "plog" else {}
        write_log(res.log, p, robot, format=fmt, **kw)
        (back,) = read_log(p, robot)
        assert back.n == res.log.n
        np.testing.assert_allclose(back.q, res.log.q, atol=1e-12)
        if fmt != "plog":  # the plog reader filters the 1 kHz force onto the joints
            np.testing.assert_allclose(back.wrench, res.log.wrench, atol=1e-12)


def test_logged_resolution(robot, tmp_path):
    res = _short(robot, 5)
    p = tmp_path / "log.txt"
    write_log(res.log, p, robot, format="exc")
    rows = [ln.split() for ln in p.read_text().splitlines() if not ln.startswith("%")]
    # most numbers carry the lab's decimals (4 for motor rad, 3 for N and N.dm)
    decimals = [len(x.split(".")[1]) for r in rows[100:200] for x in r[7:13]]
    assert np.mean(np.asarray(decimals) <= 4) > 0.85
    forces = [len(x.split(".")[1]) for r in rows[100:200] for x in r[25:31]]
    assert np.mean(np.asarray(forces) <= 3) > 0.85


def test_truth_json(robot, tmp_path):
    res = _short(robot, 5)
    p = tmp_path / "t.json"
    res.write_truth(p)
    d = json.loads(p.read_text())
    assert d["format"] == "surfid-sim-truth" and d["seed"] == 5
    assert d["scene"]["surfaces"][0]["primitive"]["kind"] == "plane"
    assert d["payload"]["mass"] == 7.0 and d["noise"]["force_sigma"] == 0.7
    s = d["samples"]
    assert len(s["index"]) == int(res.truth.in_contact.sum()) > 0
    k = s["index"][10]
    np.testing.assert_allclose(s["point"][10], res.truth.point[k], atol=1e-7)
    np.testing.assert_allclose(s["normal"][10], res.truth.normal[k], atol=1e-9)
    assert d["intervals"][0]["t_start"] == pytest.approx(res.truth.intervals[0].t_start)


def test_noise_free_session(robot):
    res = _short(robot, 5, noise=SensorNoise.none())
    tr = res.truth
    np.testing.assert_allclose(res.log.wrench, tr.wrench_true, atol=1e-3)  # log rounding
    np.testing.assert_allclose(tr.bias, 0.0)


def test_payload_sweep(robot):
    res = simulate_payload_sweep(robot, dwell=1.0, move_time=0.5, rng=2,
                                 noise=SensorNoise(drift_force_sigma=0.0, drift_moment_sigma=0.0))
    log = res.log
    q5 = np.degrees(log.q[:, 4])
    assert q5.min() == pytest.approx(-90.0, abs=1e-3) and q5.max() == pytest.approx(90.0, abs=0.01)
    np.testing.assert_allclose(log.q[:, [0, 1, 2, 3, 5]], 0.0, atol=1e-9)
    # thesis eqs. 5-6 at each dwell: sqrt(fx^2 + fy^2) = m g cos(q5), fz + m g = m g sin(q5)
    mg = robot.payload.mass * robot.payload.gravity
    still = (np.abs(np.degrees(log.qd[:, 4])) < 0.01) & (np.abs(q5) < 65)
    a = np.radians(q5[still])
    w = log.wrench[still]
    lateral = np.hypot(w[:, 0], w[:, 1])
    assert np.mean(lateral - mg * np.cos(a)) == pytest.approx(0.0, abs=0.05)
    assert np.mean(w[:, 2] + mg - mg * np.sin(a)) == pytest.approx(0.0, abs=0.05)
    # and the mass back from eq. 6 alone, as the thesis did
    m = np.mean((w[:, 2] / robot.payload.gravity) / (np.sin(a) - 1.0))
    assert m == pytest.approx(7.0, abs=0.02)
    assert not res.truth.in_contact.any() and not res.truth.events


def test_limit_events_become_notes(robot):
    # the thesis start pose is 10 deg from the q5 limit: a plane needing a
    # 30 deg yaw towards -x makes limitedjoints hold the references
    from surfid.fit.primitives import Plane
    from surfid.sim import Scene, SceneSurface

    start = forward_kinematics(robot, np.radians([0, 0, 0, 90, 90, 0]), "tcp")[:3, 3]
    n = np.array([np.sin(np.radians(30)), -np.cos(np.radians(30)), 0.0])
    scene = Scene(name="yaw", surfaces=(SceneSurface(
        name="b", primitive=Plane.from_point_normal(start + np.array([0, 0.004, 0]), n)),))
    res = simulate_probing(robot, scene, hold_trajectory(robot, duration=12.0), rng=1)
    assert any(e.reason == "position" and "q5" in e.detail for e in res.truth.events)
    (note,) = [x for x in res.log.notes if "joint limit" in x.message]
    assert note.kind == "warning" and note.step == "simulate"
