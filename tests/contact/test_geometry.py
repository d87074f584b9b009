"""Contact geometry on synthetic sessions built independently in the test.

Poses are constructed from a known surface and a known ball-centre path: the
sensor frame S is placed so that the tip-ball centre (free length minus the
spring compression along z_S) lies on the path, then joint angles come from
the analytic IK (tested in tests/robot). Forces are the normal force plus
Coulomb friction against the motion, expressed in S.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from surfid.contact import (
    DEFAULT_MAX_DISAGREEMENT,
    contact_geometry,
    savgol_window,
    tip_velocity,
)
from surfid.robot import forward_kinematics, inverse_kinematics

DT = 0.005

# strategies -------------------------------------------------------------------
joint_rows = st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6)
contact_forces = st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-9.0, -0.5))

Q_START = np.radians([0, 0, 0, 90, 90, 0])  # thesis start pose: z_S along base +y
MM = 1e-3


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rotation_onto(a, b):
    """Rotation matrices (n, 3, 3) taking unit vector a (3,) onto unit vectors b (n, 3)."""
    b = np.atleast_2d(b)
    v = np.cross(a, b)
    c = b @ a
    vx = np.zeros((b.shape[0], 3, 3))
    vx[:, 0, 1], vx[:, 0, 2], vx[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    vx = vx - vx.transpose(0, 2, 1)
    return np.eye(3) + vx + vx @ vx / (1.0 + c)[:, None, None]


def session(robot, centers, tool_axes, forces_base):
    """Joint angles and the contact wrench in S for given ball centres, tool axes, forces.

    centers (n, 3) [m]: tip-ball centres; tool_axes (n, 3): z_S in base (pointing into the
    surface); forces_base (n, 3) [N]: force of the surface on the tool, base axes.
    """
    r0 = forward_kinematics(robot, Q_START, "sensor")[:3, :3]
    rot = rotation_onto(r0[:, 2], unit(tool_axes)) @ r0
    f_sensor = np.einsum("nji,nj->ni", rot, forces_base)  # R^T F
    compression = -f_sensor[:, 2] / robot.tool.spring_constant
    s2b = np.tile(np.eye(4), (len(centers), 1, 1))
    s2b[:, :3, :3] = rot
    s2b[:, :3, 3] = centers - (robot.tool.free_length - compression)[:, None] * rot[:, :, 2]
    q, ok, lim = inverse_kinematics(robot, s2b, "sensor").select(seed=Q_START)
    assert ok.all() and lim.all()
    assert_allclose(forward_kinematics(robot, q, "sensor"), s2b, atol=1e-9)
    wrench = np.zeros((len(centers), 6))
    wrench[:, :3] = f_sensor
    return q, wrench, compression


def plane_slide(robot, *, mu=0.2, tool="force", n=400, speed=10 * MM, force=4.0):
    """Ball sliding at constant speed on a tilted plane, with Coulomb friction."""
    normal = unit([-0.2, -1.0, 0.1])  # outward: towards the tool (which looks along +y)
    u = unit(np.cross(normal, [1.0, 0.0, 0.0]))  # sliding direction, in the plane
    t = np.arange(n) * DT
    c0 = np.array([0.85, 0.31, 1.585])
    centers = c0 + speed * t[:, None] * u
    f_normal = force / math.hypot(1.0, mu)
    f_base = np.tile(f_normal * (normal - mu * u), (n, 1))
    if tool == "force":  # thesis controller: lateral forces zeroed, tool along -F
        axes = -unit(f_base)
    else:  # tool exactly normal to the surface
        axes = np.tile(-normal, (n, 1))
    q, wrench, compression = session(robot, centers, axes, f_base)
    contact_point = c0 - robot.tool.tip_radius * normal
    return t, q, wrench, normal, float(normal @ contact_point), centers, compression


def angle(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


# the start pose, by hand --------------------------------------------------------


def test_start_pose_wall_by_hand(robot):
    # lab-setup.md: at q = (0,0,0,90°,90°,0) S is at (850, 100, 1585) mm with z_S along +y;
    # free length 230 mm to the ball centre, k = 0.35 N/mm: 4 N compresses 11.4 mm;
    # tip radius 1 mm
    t = np.arange(4) * DT
    q = np.tile(Q_START, (4, 1))
    w = np.tile([0.3, -0.2, -4.0, 0.01, 0.02, 0.0], (4, 1))
    geo = contact_geometry(robot, t, q, w, estimator="tool")
    c = 4.0 / 0.35 * MM
    assert_allclose(geo.compression, c, rtol=1e-12)
    assert_allclose(c, 11.4 * MM, atol=0.05 * MM)
    assert_allclose(geo.centers_base, [[0.850, 0.100 + 0.230 - c, 1.585]] * 4, atol=1e-12)
    assert_allclose(geo.normals_tool, [[0, -1, 0]] * 4, atol=1e-12)
    assert_allclose(geo.points_base, [[0.850, 0.100 + 0.230 - c + 0.001, 1.585]] * 4, atol=1e-12)
    # force direction: S is the flange turned 45° about z6 (= base +y here)
    assert_allclose(np.linalg.norm(geo.force_base, axis=1), math.sqrt(0.09 + 0.04 + 16))
    assert_allclose(geo.force_base[:, 1], -4.0, atol=1e-12)

    off = contact_geometry(robot, t, q, w, estimator="tool", compensate_spring=False)
    assert_allclose(off.centers_base[:, 1], 0.330, atol=1e-12)
    assert_allclose(off.points_base - geo.points_base, [[0, c, 0]] * 4, atol=1e-12)


@given(st.lists(joint_rows, min_size=2, max_size=6), contact_forces)
def test_ball_centre_and_contact_point_for_any_pose(robot, rows, force):
    # independent construction from the sensor pose: centre = o_S + (L - F/k) z_S and the
    # contact point one tip radius from it along the inward normal
    q = np.array(rows)
    n = len(q)
    t = np.arange(n) * DT
    w = np.zeros((n, 6))
    w[:, :3] = force
    s2b = forward_kinematics(robot, q, "sensor")
    c = -force[2] / robot.tool.spring_constant
    centre = s2b[:, :3, 3] + (robot.tool.free_length - c) * s2b[:, :3, 2]
    # (with the friction removed along an arbitrary velocity the force estimate may
    # vanish; "auto" then falls back to the tool axis)
    for estimator, remove in (("tool", True), ("auto", True), ("force", False)):
        geo = contact_geometry(robot, t, q, w, estimator=estimator, remove_friction=remove)
        assert_allclose(geo.centers_base, centre, atol=1e-12)
        assert_allclose(np.linalg.norm(geo.normals_base, axis=1), 1.0, atol=1e-12)
        assert_allclose(geo.points_base, centre - robot.tool.tip_radius * geo.normals_base,
                        atol=1e-12)
        assert_allclose(geo.normals_tool, -s2b[:, :3, 2], atol=1e-12)
        assert_allclose(geo.force_base, np.einsum("nij,j->ni", s2b[:, :3, :3], force),
                        atol=1e-12)
        assert ((geo.angle >= 0) & (geo.angle <= np.pi)).all()
        assert ((geo.weights >= 0) & (geo.weights <= 1)).all()


# plane with friction ------------------------------------------------------------


def test_friction_removed_on_a_plane_with_the_thesis_controller(robot):
    # the controller zeroes the lateral forces, so the tool axis follows the total force,
    # tilted by atan(mu) from the normal; the friction-corrected force direction is not
    mu = 0.2
    t, q, w, normal, offset, centers, _comp = plane_slide(robot, mu=mu, tool="force")
    geo = contact_geometry(robot, t, q, w, estimator="force")
    tilt = math.degrees(math.atan(mu))
    assert_allclose(angle(geo.normals_force, normal), 0.0, atol=1e-5)
    assert_allclose(angle(geo.normals_tool, normal), tilt, atol=1e-5)
    assert_allclose(np.degrees(geo.angle), tilt, atol=1e-5)
    assert_allclose(geo.centers_base, centers, atol=1e-9)
    assert_allclose(geo.points_base @ normal, offset, atol=1e-9)  # contact points on the plane
    assert_allclose(geo.speed, 10 * MM, rtol=1e-6)

    raw = contact_geometry(robot, t, q, w, estimator="force", remove_friction=False)
    assert_allclose(angle(raw.normals_force, normal), tilt, atol=1e-5)

    tool = contact_geometry(robot, t, q, w, estimator="tool")
    # contact point one radius along the tilted axis: 1 mm (1 - cos 11.3°) = 19.4 µm off
    assert_allclose(tool.points_base @ normal - offset, 1e-3 * (1 - math.cos(math.atan(mu))),
                    atol=1e-9)

    auto = contact_geometry(robot, t, q, w)
    assert auto.estimator == "auto" and auto.use_force.all()
    assert_allclose(auto.normals_base, geo.normals_force, atol=1e-12)
    # weights: force 4 N -> 16 / (16 + 4); the sliding speed counts across the force,
    # which is tilted by atan(mu) from the normal: 10 mm/s cos(atan mu) -> s^2 / (s^2 + 4)
    s2 = (10.0 * math.cos(math.atan(mu))) ** 2
    assert_allclose(auto.weights, 0.8 * s2 / (s2 + 4.0), rtol=1e-6)


def test_friction_removal_ignores_the_velocity_lean_from_a_breathing_spring(robot):
    # Issue 12, item 3: the ball slides along a plane while the normal force breathes
    # (4 N +- 15 % at 0.7 Hz, the force loop's error), so the spring compression, and
    # with it the flange, moves along the normal by +-1.7 mm while the ball centre stays
    # on the plane. The estimated velocity takes the joints' part at 4 Hz and the
    # compression's at 1 Hz, so it leans out of the tangent plane; removing the force
    # along that velocity tilted the normal by the lean (degrees along the path).
    # Coulomb friction is one coefficient: turning the force by atan(mu) towards the
    # motion, within the plane of force and velocity, does not see the lean.
    mu, n = 0.15, 1600
    normal = unit([-0.2, -1.0, 0.1])
    u = unit(np.cross(normal, [1.0, 0.0, 0.0]))
    t = np.arange(n) * DT
    centers = np.array([0.85, 0.31, 1.585]) + 10 * MM * t[:, None] * u
    fn = 4.0 * (1.0 + 0.15 * np.sin(2 * np.pi * 0.7 * t))
    f_base = (fn / math.hypot(1.0, mu))[:, None] * (normal - mu * u)
    q, w, _ = session(robot, centers, -unit(f_base), f_base)
    geo = contact_geometry(robot, t, q, w, estimator="force")
    inner = slice(200, n - 200)  # away from the differentiator's edges
    err = angle(geo.normals_force[inner], normal)
    # independent reference: the lean of the estimated velocity out of the plane is what
    # the old removal turned the normal by; it is large here
    lean = np.degrees(np.arcsin(np.abs(unit(geo.velocity_base[inner]) @ normal)))
    assert lean.max() > 10.0
    # the one friction coefficient is estimated from the leans, which average out
    # over the run (to 0.6° here: 5.6 periods of the breathing); the old removal was
    # off by the lean itself, up to 15°
    assert err.max() < 1.0
    assert np.sqrt(np.mean(err**2)) < 1.0 < np.sqrt(np.mean(lean**2))
    assert_allclose(geo.friction[inner], mu, atol=0.015)
    # every sample slides (the lean is cut symmetrically about the friction angle)
    assert geo.use_force[inner].all()


def test_friction_removed_with_the_tool_normal_to_the_plane(robot):
    mu = 0.3
    t, q, w, normal, offset, _, _ = plane_slide(robot, mu=mu, tool="normal")
    geo = contact_geometry(robot, t, q, w, estimator="force")
    raw = contact_geometry(robot, t, q, w, estimator="force", remove_friction=False)
    assert_allclose(angle(geo.normals_force, normal), 0.0, atol=1e-5)
    assert_allclose(angle(raw.normals_force, normal), math.degrees(math.atan(mu)), atol=1e-5)
    assert_allclose(angle(geo.normals_tool, normal), 0.0, atol=1e-5)
    assert_allclose(geo.points_base @ normal, offset, atol=1e-9)


def test_breathing_is_no_sliding(robot):
    # a ball at rest, friction sticking inside its cone, and a slow force error along
    # the tool (1 N at 0.5 Hz, below the velocity smoothing): the compression estimate,
    # 2.9 mm per N, breathes with it, so the ball centre computed from the joints and
    # the compression moves along the force at up to 9 mm/s. That is no sliding
    # direction: the raw force must be kept (removing
    # its component along that velocity leaves the friction as the "normal")
    n = 400
    t = np.arange(n) * DT
    normal = unit([0.0, -1.0, 0.0])
    f_base = np.tile(4.0 * normal + 0.3 * unit([1.0, 0.0, 0.0]), (n, 1))
    centers = np.tile([0.85, 0.31, 1.585], (n, 1))
    q, wrench, _ = session(robot, centers, np.tile(-normal, (n, 1)), f_base)
    wrench[:, 2] += 1.0 * np.sin(2 * np.pi * 0.5 * t)
    geo = contact_geometry(robot, t, q, wrench, estimator="force")
    raw = unit(np.einsum("nij,nj->ni", forward_kinematics(robot, q, "sensor")[:, :3, :3],
                         wrench[:, :3]))
    assert np.median(geo.speed) > 5 * MM  # the breathing the velocity sees
    assert_allclose(angle(geo.normals_force, raw), 0.0, atol=1e-4)
    assert angle(geo.normals_force, normal).max() < math.degrees(math.atan(0.3 / 3.0))


def test_auto_falls_back_to_the_tool_axis(robot):
    t, q, w, _normal, _, _, _ = plane_slide(robot, mu=0.2, tool="force")
    # a stationary contact: no sliding direction, so the force estimate is not trusted
    still_q = np.tile(q[0], (len(t), 1))
    still = contact_geometry(robot, t, still_q, w)
    assert not still.use_force.any()
    assert_allclose(still.speed, 0.0, atol=1e-12)
    assert_allclose(still.normals_base, still.normals_tool)
    assert_allclose(still.weights, 0.8)  # force weight only
    forced = contact_geometry(robot, t, still_q, w, estimator="force")
    assert_allclose(forced.weights, 0.0, atol=1e-12)  # speed weight 0
    # a disagreement above the limit (here the limit is lowered below atan(0.2))
    strict = contact_geometry(robot, t, q, w, max_disagreement=math.radians(5))
    assert not strict.use_force.any()
    assert DEFAULT_MAX_DISAGREEMENT > math.atan(0.3)


# cylinder: spring compensation ---------------------------------------------------


def cylinder_arc(robot, *, mu=0.1, n=800, force=4.0):
    """Ball on the thesis' horizontal cylinder (r = 400 mm, surface 100 mm in front of
    the uncompressed tip at the start pose), tool reoriented normal to it."""
    radius = 0.400
    axis_point = np.array([0.0, 0.330 + 0.100 + radius, 1.585])  # axis along base x
    t = np.arange(n) * DT
    phi = np.radians(-5.0 + 10.0 * t / t[-1])
    normal = np.column_stack([np.zeros(n), -np.cos(phi), np.sin(phi)])
    x = 0.85 + 0.01 * t
    rr = radius + robot.tool.tip_radius
    centers = np.column_stack([x, axis_point[1] + rr * normal[:, 1],
                               axis_point[2] + rr * normal[:, 2]])
    vel = np.gradient(centers, t, axis=0)  # only to orient the friction (as the simulator)
    u = unit(vel - np.sum(vel * normal, axis=1, keepdims=True) * normal)
    f_base = force * (normal - mu * u)
    q, wrench, compression = session(robot, centers, -normal, f_base)
    return t, q, wrench, normal, axis_point, radius, compression


def radial_distance(points, axis_point):
    d = points - axis_point
    return np.hypot(d[:, 1], d[:, 2])


def test_cylinder_contact_points_and_spring(robot):
    t, q, w, normal, axis_point, radius, comp = cylinder_arc(robot)
    assert_allclose(comp, 4.0 / 350.0, rtol=1e-9)
    geo = contact_geometry(robot, t, q, w, estimator="tool")
    assert_allclose(radial_distance(geo.points_base, axis_point), radius, atol=1e-9)
    assert_allclose(radial_distance(geo.centers_base, axis_point), radius + 1e-3, atol=1e-9)
    off = contact_geometry(robot, t, q, w, estimator="tool", compensate_spring=False)
    # without compensation the points sit 11.4 mm inside the material
    assert_allclose(radial_distance(off.points_base, axis_point), radius - 4.0 / 350.0, atol=1e-9)

    force = contact_geometry(robot, t, q, w, estimator="force")
    inner = slice(100, -100)
    raw = contact_geometry(robot, t, q, w, estimator="force", remove_friction=False)
    # friction left in tilts the force by atan(0.1) = 5.7°
    assert_allclose(angle(raw.normals_force, normal), math.degrees(math.atan(0.1)), atol=1e-5)
    err = angle(force.normals_force, normal)
    assert err[inner].max() < 0.01  # degrees; the path curvature costs a little
    assert err.max() < 0.01
    assert_allclose(radial_distance(force.points_base, axis_point), radius, atol=1e-7)


# masks, NaN, summary, errors -----------------------------------------------------


def test_nan_rows_and_mask(robot):
    t, q, w, _normal, _, _, _ = plane_slide(robot, mu=0.2, n=200)
    q = q.copy()
    q[50] = np.nan
    mask = np.ones(200, bool)
    mask[:20] = False
    geo = contact_geometry(robot, t, q, w, mask=mask)
    assert np.isnan(geo.points_base[50]).all() and geo.weights[50] == 0.0
    assert (geo.weights[:20] == 0).all()
    keep = np.ones(200, bool)
    keep[:20] = keep[50] = False
    assert (geo.weights[keep] > 0.5).all()
    assert np.isfinite(geo.points_base[keep]).all()
    pts, nrm, wts = geo.fit_inputs()
    assert pts.shape == (keep.sum(), 3) and nrm.shape == pts.shape and wts.shape == (keep.sum(),)
    pts2, _, _ = geo.fit_inputs(mask=np.arange(200) < 100)
    assert pts2.shape == (100 - 21, 3)


def test_summary_and_to_dict(robot):
    t, q, w, _, _, _, _ = plane_slide(robot, mu=0.2, n=200)
    geo = contact_geometry(robot, t, q, w)
    d = geo.to_dict()
    json.dumps(d)
    assert d["estimator"] == "auto" and d["fraction_force"] == 1.0
    assert_allclose(d["angle_median_rad"], math.atan(0.2), atol=1e-5)
    assert_allclose(d["compression_median_m"], 4.0 / 350.0, rtol=1e-9)
    assert d["n_weighted"] == 200 and d["tip_radius_m"] == 1e-3
    empty = contact_geometry(robot, t, q, w, mask=np.zeros(200, bool)).summary()
    assert empty["n_weighted"] == 0 and empty["angle_median_rad"] is None


def test_bad_inputs_raise(robot):
    t, q, w, _, _, _, _ = plane_slide(robot, n=20)
    with pytest.raises(ValueError, match="estimator: expected one of tool, force, auto"):
        contact_geometry(robot, t, q, w, estimator="normal")
    with pytest.raises(ValueError, match=r"q: expected shape \(20, 6\), got \(19, 6\)"):
        contact_geometry(robot, t, q[1:], w)
    with pytest.raises(ValueError, match=r"wrench: expected shape \(20, 6\)"):
        contact_geometry(robot, t, q, w[1:])
    with pytest.raises(ValueError, match=r"mask: expected shape \(20,\)"):
        contact_geometry(robot, t, q, w, mask=[True])
    with pytest.raises(ValueError, match="speed_scale: expected a finite value > 0"):
        contact_geometry(robot, t, q, w, speed_scale=0.0)


# velocity ------------------------------------------------------------------------


def test_tip_velocity_exact_for_quadratics_and_split_at_gaps():
    t = np.arange(600) * DT
    t[300:] += 0.5  # a gap
    p = np.column_stack([0.02 * t, 0.3 * t**2 - t, np.ones(600)])
    valid = np.ones(600, bool)
    valid[100] = False
    v = tip_velocity(t, p, valid=valid)
    assert np.isnan(v[100]).all()
    ok = valid
    assert_allclose(v[ok, 0], 0.02, atol=1e-12)
    assert_allclose(v[ok, 1], 0.6 * t[ok] - 1.0, atol=1e-9)
    assert_allclose(v[ok, 2], 0.0, atol=1e-10)
    # short stretches: two samples -> a difference, one sample -> NaN
    p2 = np.column_stack([0.02 * np.arange(5) * DT, np.zeros(5), np.zeros(5)])
    v2 = tip_velocity(np.arange(5) * DT, p2, valid=[True, True, False, True, False])
    assert_allclose(v2[:2, 0], 0.02)
    assert np.isnan(v2[2:]).all()


def test_tip_velocity_smooths_noise(rng):
    t = np.arange(2000) * DT
    p = np.column_stack([0.012 * t, np.zeros(2000), np.zeros(2000)])
    noisy = p + rng.normal(0.0, 0.3e-3, p.shape)  # 0.3 mm of position noise
    v = tip_velocity(t, noisy)
    assert np.std(v[200:-200, 0] - 0.012) < 1.5e-3
    assert abs(np.mean(v[:, 0]) - 0.012) < 3e-4


def test_savgol_window_tracks_the_cutoff():
    assert savgol_window(1.0, 200.0) == 191
    assert savgol_window(2.0, 200.0) < savgol_window(1.0, 200.0)
    assert savgol_window(1000.0, 200.0) <= 5
    with pytest.raises(ValueError, match="cutoff: expected a finite frequency > 0"):
        tip_velocity([0.0, 1.0], [[0, 0, 0], [1, 0, 0]], cutoff=0.0)


# reorientation and sticking (the roundtrip benchmark's transients) ------------


def reorientation(robot, *, n=1400, tilt0_deg=30.0, rate_deg=6.0, force=4.0, mu=0.2):
    """Ball held still on a plane while the controller turns the tool towards the normal.

    The ball does not slide, so the (static) friction force can point anywhere in
    its cone; here it is mu * N along a fixed tangent direction. The tool axis
    starts ``tilt0_deg`` off the normal and turns at ``rate_deg``/s.
    """
    normal = unit([-0.2, -1.0, 0.1])
    tang = unit(np.cross(normal, [1.0, 0.0, 0.0]))
    t = np.arange(n) * DT
    tilt = np.radians(np.maximum(tilt0_deg - rate_deg * t, 0.0))
    axes = -(np.cos(tilt)[:, None] * normal + np.sin(tilt)[:, None] * tang)
    f_normal = force / math.hypot(1.0, mu)
    f_base = np.tile(f_normal * (normal + mu * tang), (n, 1))
    centers = np.tile([0.85, 0.31, 1.585], (n, 1))
    q, wrench, _ = session(robot, centers, axes, f_base)
    return t, q, wrench, normal, tilt, mu


def test_auto_uses_the_force_direction_while_the_tool_turns(robot):
    # during the thesis' reorientation the tool axis lags the surface by up to the
    # reorientation angle (45° on the thesis plane); the raw force direction stays
    # within the friction cone, atan(mu) of the normal (independent bound)
    t, q, w, normal, tilt, mu = reorientation(robot)
    geo = contact_geometry(robot, t, q, w)
    turning = np.degrees(tilt) > 1.0  # the turn goes on until the tilt reaches 0
    inner = turning & (t > 0.6) & (t < t[turning][-1] - 0.6)  # away from the filter edges
    assert inner.sum() > 100
    assert geo.use_force[inner].all()
    err = angle(geo.normals_base[inner], normal)
    assert err.max() <= math.degrees(math.atan(mu)) + 1e-6
    assert_allclose(err, math.degrees(math.atan(mu)), atol=1e-6)  # no removal when still
    # the tool axis there is off by the remaining tilt
    assert_allclose(angle(geo.normals_tool[inner], normal), np.degrees(tilt[inner]), atol=1e-6)
    # once the tool is still (and the contact sticks), auto keeps the tool axis
    settled = (t > t[turning][-1] + 1.0)
    assert settled.sum() > 50
    assert not geo.use_force[settled].any()
    assert_allclose(geo.normals_base[settled],
                    np.broadcast_to(normal, (int(settled.sum()), 3)), atol=1e-9)


def test_sticking_contact_keeps_the_raw_force_direction(robot):
    # with the ball still, the velocity is noise: removing "friction" along it took
    # the normal force itself away (20-70° errors on the simulated plane); the raw
    # force direction stays inside the friction cone
    t, q, w, normal, _, mu = reorientation(robot, tilt0_deg=0.0)
    rng = np.random.default_rng(0)
    geo = contact_geometry(robot, t, q, w + np.column_stack(
        [np.zeros((len(t), 2)), rng.normal(0, 0.02, len(t)), np.zeros((len(t), 3))]),
        estimator="force")
    err = angle(geo.normals_force, normal)
    assert np.nanmax(err) < math.degrees(math.atan(mu)) + 0.5
