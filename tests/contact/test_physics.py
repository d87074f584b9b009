"""Physics acceptance on a simulated session: spring compression and friction.

One closed-loop session (surfid.sim: the thesis controller, the pen on its
0.35 N/mm spring, Coulomb friction, JR3-like white noise) on the thesis
cylinder (r = 400 mm, mu = 0.1), run once per module:

- spring: fitting a cylinder to the contact points gives the radius right with
  the compression compensated and about 11 mm (F_ref / k = 4 N / 0.35 N/mm)
  too small without it;
- friction: force-direction normals with the friction left in are tilted by
  about atan(mu) towards the friction force; removed, they are not.

The path is the thesis circle (radius 150 mm, 80 s) laid onto the drum (the
feed-forward follows the surface, so the controller holds F_ref and the
compression is nearly constant) after a short approach; the sensor's slow
bias drift is switched off (bias calibration is ``surfid.calibration``'s job,
not what is tested here).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from surfid import fit
from surfid.contact import contact_geometry, filtered_contact_wrench, segment_contacts
from surfid.sim import scene as sim_scene
from surfid.sim import sensor as sim_sensor
from surfid.sim import simulate as sim_simulate
from surfid.sim import trajectory as sim_trajectory

CIRCLE_RADIUS = 0.150  # thesis 6.2: circle of radius 150 mm ...
CIRCLE_PERIOD = 80.0  # ... in 80 s
APPROACH_GAP = 0.005  # start 5 mm in front of the drum instead of 100 mm (faster)
HOLD = 4.0  # dwell after touch-down before the circle starts [s]
SETTLED_BAND = 0.5  # [N]: keep only the settled contact (see test_spring_compensation)


def drum_circle(robot, cylinder):
    """Cartesian feed-forward: the thesis circle wrapped onto the drum, tool normal to it."""
    from surfid.robot import forward_kinematics, solve_ik

    q0 = np.array(sim_trajectory.THESIS_START)
    start = forward_kinematics(robot, q0, "tcp")
    start[1, 3] += 0.100 - APPROACH_GAP  # along the tool (base +y) towards the surface
    q_start = solve_ik(robot, start, "tcp", seed=q0)
    tw = np.linspace(0.0, CIRCLE_PERIOD, 401)
    theta = 2 * np.pi * tw / CIRCLE_PERIOD
    x = -CIRCLE_RADIUS * (1 - np.cos(theta))  # along the axis (base x)
    phi = CIRCLE_RADIUS * np.sin(theta) / cylinder.radius  # around it
    rr = cylinder.radius + robot.tool.tip_radius
    centre = np.column_stack([x, -rr * np.cos(phi), rr * np.sin(phi)])
    pos = np.vstack([start[:3, 3], start[:3, 3] + centre - centre[0]])
    t = np.concatenate([[0.0], HOLD + tw])
    rotvecs = np.zeros((t.size, 3))
    rotvecs[1:, 0] = -phi  # keep the tool axis (+y at the start) pointing at the axis
    wait = np.zeros(t.size, bool)
    wait[0] = True
    return sim_trajectory.cartesian_trajectory(
        robot, t, pos, rotvecs=rotvecs, q_start=q_start, force_control=True, wait=wait
    )


@pytest.fixture(scope="module")
def session(robot):
    scene = sim_scene.load_scene("cylinder", robot)
    (surface,) = scene.surfaces
    noise = dataclasses.replace(
        sim_sensor.SensorNoise(), drift_force_sigma=0.0, drift_moment_sigma=0.0
    )
    res = sim_simulate.simulate_probing(
        robot, scene, drum_circle(robot, surface.primitive), noise=noise, rng=2000
    )
    log = res.log
    wrench = filtered_contact_wrench(robot, log)
    seg = segment_contacts(log.t, wrench, valid=log.valid, settle_band=SETTLED_BAND)
    return {"res": res, "log": log, "wrench": wrench, "seg": seg, "surface": surface}


def fitted_radius(points, normals, weights):
    f = fit.fit_cylinder(points, normals, distance_threshold=3e-3,
                         angle_threshold=math.radians(15), weights=weights, rng=0)
    return f.model.radius, f


def test_session_is_a_controlled_contact(session):
    seg, res = session["seg"], session["res"]
    assert len(seg.segments) == 1
    assert seg.n_used > 0.8 * CIRCLE_PERIOD / 0.005
    assert not (seg.used & ~res.truth.in_contact).any()


def test_spring_compensation(robot, session):
    # With the ball pressed at F_ref the spring is compressed by about 4 N / 350 N/m =
    # 11.4 mm. Compensated, the contact points lie on the drum and the fitted radius is
    # right; not compensated, they lie about 11 mm inside it and the radius comes out
    # about 11 mm too small. (The fitted radius of a +-21° patch amplifies any
    # position-dependent part of the compression: a 0.3 mm depth pattern over a 28 mm
    # sagitta moves the radius by 4 mm; hence the settled band and the tolerance.)
    log, w, seg, surface = session["log"], session["wrench"], session["seg"], session["surface"]
    true_radius = surface.primitive.radius
    on = contact_geometry(robot, log.t, log.q, w, mask=seg.used)
    off = contact_geometry(robot, log.t, log.q, w, mask=seg.used, compensate_spring=False)
    r_on, fit_on = fitted_radius(*on.fit_inputs())
    r_off, _ = fitted_radius(*off.fit_inputs())
    compression = float(np.median(on.compression[seg.used]))
    depth_off = float(np.mean(surface.primitive.signed_distance(off.points_base[seg.used])))
    depth_on = float(np.mean(surface.primitive.signed_distance(on.points_base[seg.used])))
    print(
        f"\nspring: median compression {compression * 1e3:.2f} mm (4 N / k = "
        f"{4.0 / robot.tool.spring_constant * 1e3:.2f} mm); fitted radius "
        f"{r_on * 1e3:.2f} mm compensated (error {(r_on - true_radius) * 1e3:+.2f} mm), "
        f"{r_off * 1e3:.2f} mm not compensated (error {(r_off - true_radius) * 1e3:+.2f} mm); "
        f"mean distance of the points to the true drum {depth_on * 1e3:+.3f} mm "
        f"compensated, {depth_off * 1e3:+.2f} mm not"
    )
    assert 10e-3 < compression < 12.5e-3
    assert abs(r_on - true_radius) < 1.5e-3
    assert abs(depth_on) < 0.3e-3
    assert abs(depth_off + compression) < 0.5e-3  # the points sit one compression inside
    assert -16e-3 < r_off - true_radius < -8e-3  # about 11 mm too small
    assert fit_on.kind == "cylinder"


def test_friction_removal(robot, session):
    # Coulomb friction mu Fn acts against the sliding velocity, so the contact force is
    # tilted by atan(mu) from the normal towards the friction force. Measured against
    # the simulator's true normals where the tip slides (speed above 5 mm/s).
    log, w, seg, res, surface = (session[k] for k in ("log", "wrench", "seg", "res", "surface"))
    mu = surface.friction
    truth = res.truth
    raw = contact_geometry(robot, log.t, log.q, w, mask=seg.used, estimator="force",
                           remove_friction=False)
    fixed = contact_geometry(robot, log.t, log.q, w, mask=seg.used, estimator="force")
    sliding = seg.used & (fixed.speed > 5e-3)
    assert sliding.sum() > 0.8 * seg.n_used
    friction_dir = truth.friction_force[sliding]
    friction_dir /= np.linalg.norm(friction_dir, axis=1, keepdims=True)

    def bias(geo):
        """Mean tilt [deg] of the force normals towards the friction force."""
        s = np.sum(geo.normals_force[sliding] * friction_dir, axis=1)
        return float(np.degrees(np.mean(np.arcsin(np.clip(s, -1.0, 1.0)))))

    def error(geo):
        """Median angle [deg] to the true normal (bias plus noise)."""
        c = np.sum(geo.normals_force[sliding] * truth.normal[sliding], axis=1)
        return float(np.degrees(np.median(np.arccos(np.clip(c, -1.0, 1.0)))))

    expected = math.degrees(math.atan(mu))
    b_raw, b_fixed = bias(raw), bias(fixed)
    print(
        f"\nfriction: mu = {mu:g}, atan(mu) = {expected:.2f} deg; force-normal tilt towards "
        f"the friction force {b_raw:.2f} deg with friction left in, {b_fixed:+.3f} deg "
        f"removed; median angle to the true normal {error(raw):.2f} / {error(fixed):.2f} "
        f"deg; tool axis vs corrected force normal (median) "
        f"{math.degrees(fixed.summary()['angle_median_rad']):.2f} deg"
    )
    assert abs(b_raw - expected) < 1.0  # biased by about atan(mu)
    assert abs(b_fixed) < 0.1 * expected  # removed: not biased
    assert error(fixed) < error(raw)
    # the default ("auto") estimator takes the corrected force normals while sliding
    auto = contact_geometry(robot, log.t, log.q, w, mask=seg.used)
    assert auto.use_force[sliding].mean() > 0.95
