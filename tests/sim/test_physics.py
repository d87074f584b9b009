"""The pen-and-surface contact: compression, normal force, friction, edges."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from surfid.fit.primitives import Cylinder, Plane, Sphere
from surfid.robot import forward_kinematics
from surfid.sim import (
    THESIS_START,
    AxialBounds,
    CapBounds,
    ContactModel,
    ControllerParams,
    PhysicsParams,
    RectBounds,
    Scene,
    SceneSurface,
    SensorNoise,
    cartesian_trajectory,
    simulate_probing,
)
from surfid.sim.physics import _Kernel, resultant
from surfid.wrench.gravity import compensate_gravity

points = st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3)


def _wall(offset=-0.229, friction=0.0, k=1e6, normal=(0, 0, -1), bounds=None):
    return SceneSurface(name="wall", primitive=Plane(normal=normal, offset=offset),
                        stiffness=k, friction=friction, bounds=bounds)


def _model(robot, *surfaces, **params):
    return ContactModel(Scene(name="t", surfaces=surfaces), robot.tool, PhysicsParams(**params))


def test_normal_contact_series_springs(robot):
    # pen along +z, wall at z = 0.229, ball radius 1 mm: 2 mm of interference
    k_s, k_c = robot.tool.spring_constant, 1e6
    c, contacts = _model(robot, _wall()).solve((0, 0, 0), (0, 0, 1), (0, 0, 0), 0.0)
    fn = 0.002 / (1 / k_s + 1 / k_c)  # two springs in series
    assert contacts[0].normal_force == pytest.approx(fn, rel=1e-9)
    assert c == pytest.approx(fn / k_s, rel=1e-9)
    # the true surface point is on the wall, the ball centre pushed back by c
    assert contacts[0].point[2] == pytest.approx(0.229)


def test_free_air(robot):
    c, contacts = _model(robot, _wall(offset=-0.5)).solve((0, 0, 0), (0, 0, 1), (0, 0, 0), 0.0)
    assert c == 0.0 and contacts == []


def test_inclined_plane_frictionless_force_along_normal(robot):
    tilt = math.radians(25)
    n = (math.sin(tilt), 0.0, -math.cos(tilt))
    wall = SceneSurface(name="w", primitive=Plane.from_point_normal((0, 0, 0.228), n),
                        friction=0.0)
    c, contacts = _model(robot, wall).solve((0, 0, 0), (0, 0, 1), (0.01, 0, 0), 0.0)
    (con,) = contacts
    np.testing.assert_allclose(con.force, np.asarray(n) * con.normal_force, atol=1e-12)
    # the spring carries the axial part: k c = Fn cos(tilt)
    assert robot.tool.spring_constant * c == pytest.approx(con.normal_force * math.cos(tilt),
                                                           rel=1e-7)


def test_friction_opposes_sliding(robot):
    mu = 0.3
    _c, contacts = _model(robot, _wall(friction=mu)).solve((0, 0, 0), (0, 0, 1), (0.02, 0.01, 0),
                                                          0.0)
    (con,) = contacts
    f = np.asarray(con.friction)
    v = np.array([0.02, 0.01, 0.0])
    eps = PhysicsParams().slip_velocity
    expect = -mu * con.normal_force * v / math.sqrt(v @ v + eps**2)
    np.testing.assert_allclose(f, expect, rtol=1e-9)


def test_friction_on_inclined_pen_loads_the_spring(robot):
    # sliding in the direction the pen leans forward: friction pulls the ball
    # back towards the flange, so more of the force goes into the spring
    tilt = math.radians(30)
    n = (math.sin(tilt), 0.0, -math.cos(tilt))
    tangent = np.array([math.cos(tilt), 0.0, math.sin(tilt)])
    res = {}
    for mu in (0.0, 0.3):
        wall = SceneSurface(name="w", primitive=Plane.from_point_normal((0, 0, 0.227), n),
                            friction=mu)
        c, (con,) = _model(robot, wall).solve((0, 0, 0), (0, 0, 1), tuple(0.02 * tangent), 0.0)
        res[mu] = (c, con)
    c0, _con0 = res[0.0]
    c1, con1 = res[0.3]
    assert c1 > c0
    k = robot.tool.spring_constant
    axial = -np.asarray(con1.force) @ np.array([0, 0, 1.0])
    assert k * c1 == pytest.approx(axial, rel=1e-7)


def test_end_stop(robot):
    c, (con,) = _model(robot, _wall(offset=-0.19), stroke=0.03).solve(
        (0, 0, 0), (0, 0, 1), (0, 0, 0), 0.0)
    assert c > 0.03
    assert con.normal_force > 1000.0  # the pen bottoms out: rigid


def test_convex_edge_rolls_and_counts_once(robot):
    # a ridge along y at x = 0, z = 0.2295: faces sloping away at 30 degrees
    s30, c30 = 0.5, math.sqrt(3) / 2
    ridge = np.array([0.0, 0.0, 0.2295])
    faces = []
    for name, sign in (("a", 1.0), ("b", -1.0)):
        n = np.array([sign * s30, 0.0, -c30])
        down = np.array([sign * c30, 0.0, s30])
        faces.append(SceneSurface(
            name=name, primitive=Plane.from_point_normal(ridge, n), friction=0.0,
            bounds=RectBounds(center=ridge + 0.05 * down, u_axis=(0, 1, 0),
                              half_size=(0.1, 0.05))))
    model = _model(robot, *faces)
    forces = []
    for x in np.linspace(-0.002, 0.002, 81):
        _c, contacts = model.solve((x, 0, 0), (0, 0, 1), (0, 0, 0), 0.0)
        assert len(contacts) == 1
        forces.append(resultant(contacts, (x, 0, 0))[0])
    f = np.asarray(forces)
    # right above the ridge the edge pushes straight back, and the lateral force
    # turns smoothly from one face's normal to the other's
    np.testing.assert_allclose(f[40, 0], 0.0, atol=1e-9)
    assert np.all(np.abs(np.diff(f[:, 0])) < 0.05)
    assert f[0, 0] == pytest.approx(-f[-1, 0], rel=1e-6)


def test_concave_groove_two_contacts(robot):
    # a V-groove along y: the ball in its bottom touches both faces
    s30, c30 = 0.5, math.sqrt(3) / 2
    bottom = np.array([0.0, 0.0, 0.231])
    faces = []
    for name, sign in (("a", 1.0), ("b", -1.0)):
        n = np.array([sign * s30, 0.0, -c30])
        up = np.array([-sign * c30, 0.0, -s30])
        faces.append(SceneSurface(
            name=name, primitive=Plane.from_point_normal(bottom, n), friction=0.0,
            bounds=RectBounds(center=bottom + 0.05 * up, u_axis=(0, 1, 0),
                              half_size=(0.1, 0.05))))
    c, contacts = _model(robot, *faces).solve((0, 0, 0), (0, 0, 1), (0, 0, 0), 0.0)
    assert sorted(x.surface for x in contacts) == [0, 1]
    f, _ = resultant(contacts, (0, 0, 0))
    np.testing.assert_allclose(f[0], 0.0, atol=1e-9)  # symmetric
    assert robot.tool.spring_constant * c == pytest.approx(-f[2], rel=1e-7)


SURFACES = [
    SceneSurface(name="p", primitive=Plane(normal=[0.2, -1, 0.1], offset=0.05),
                 bounds=RectBounds(center=(0, -0.05, 0), u_axis=(1, 0, 0), half_size=(0.1, 0.05))),
    SceneSurface(name="p0", primitive=Plane(normal=[0, 0, 1], offset=0.0)),
    SceneSurface(name="c", primitive=Cylinder(axis_point=[0, 0.1, 0], axis_direction=[1, 0, 0.2],
                                              radius=0.1),
                 bounds=AxialBounds(center=(0.05, 0.1, 0), half_length=0.08)),
    SceneSurface(name="s", primitive=Sphere(center=[0, 0, 0.05], radius=0.12),
                 bounds=CapBounds(axis=(0, -1, 0), half_angle=math.radians(50))),
    SceneSurface(name="s0", primitive=Sphere(center=[0, 0, 0.05], radius=0.12)),
]


@settings(max_examples=200)
@given(p=points, i=st.integers(0, len(SURFACES) - 1))
def test_scalar_kernel_matches_vectorised_closest(p, i):
    surf = SURFACES[i]
    q, n, d = surf.closest([p])
    got = _Kernel(0, surf).closest(*p)
    if np.isinf(d[0]):
        assert math.isinf(got[0])
        return
    np.testing.assert_allclose(got[0], d[0], atol=1e-12)
    np.testing.assert_allclose(got[1:4], n[0], atol=1e-9)
    np.testing.assert_allclose(got[4:7], q[0], atol=1e-12)


def test_unbounded_closest_is_the_primitive():
    surf = SURFACES[1]
    p = np.array([[0.1, 0.2, 0.3], [0.0, 0.0, -0.1]])
    q, n, d = surf.closest(p)
    np.testing.assert_allclose(d, surf.primitive.signed_distance(p))
    np.testing.assert_allclose(q, surf.primitive.project(p))
    np.testing.assert_allclose(n, surf.primitive.normal_at(p))


# --------------------------------------------------------------------------
# acceptance: lateral forces in a closed-loop session on an inclined plane


def _slide_on_inclined_plane(robot, mu):
    """Contact a plane inclined 20 deg about base z, then slide 60 mm down base z."""
    start = forward_kinematics(robot, np.asarray(THESIS_START), "tcp")[:3, 3]
    tilt = math.radians(20)
    n = np.array([-math.sin(tilt), -math.cos(tilt), 0.0])  # towards the robot
    plane = Plane.from_point_normal(start + np.array([0, 0.004, 0]), n)
    scene = Scene(name="inclined", surfaces=(
        SceneSurface(name="board", primitive=plane, friction=mu),))
    t = [0.0, 2.0, 8.0]
    pos = [start, start, start - np.array([0, 0, 0.06])]
    traj = cartesian_trajectory(robot, t, pos, wait=[True, False, False])
    noise = SensorNoise(drift_force_sigma=0.0, drift_moment_sigma=0.0)
    return simulate_probing(robot, scene, traj, rng=7, noise=noise,
                            controller=ControllerParams(reorient=False), resolution=None)


def _sliding(res):
    tr = res.truth
    v = np.gradient(tr.tip, tr.t, axis=0)
    speed = np.linalg.norm(v, axis=1)
    sel = tr.in_contact & (speed > 0.008)
    return sel, v


@pytest.mark.parametrize("mu", [0.0, 0.3])
def test_lateral_force_from_the_physics(robot, mu):
    res = _slide_on_inclined_plane(robot, mu)
    tr, log = res.truth, res.log
    sel, v = _sliding(res)
    assert sel.sum() > 800  # about 6 s of sliding
    s2b = forward_kinematics(robot, log.q[sel], "sensor")
    rot = s2b[:, :3, :3]
    n_s = np.einsum("nji,nj->ni", rot, tr.normal[sel])  # the normal in S
    fn = tr.normal_force[sel]
    measured = compensate_gravity(robot, log.q[sel], log.wrench[sel])[:, :3]
    true = tr.contact_wrench[sel, :3]
    friction = true - fn[:, None] * n_s
    slip_s = np.einsum("nji,nj->ni", rot, v[sel])
    slip_s /= np.linalg.norm(slip_s, axis=1)[:, None]
    if mu == 0.0:
        # the force is the normal force, along the normal: lateral = Fn n_S(x, y)
        np.testing.assert_allclose(true, fn[:, None] * n_s, atol=1e-9)
        lateral = measured[:, :2].mean(axis=0)
        expect = (fn[:, None] * n_s[:, :2]).mean(axis=0)
        np.testing.assert_allclose(lateral, expect, atol=0.06)  # 0.7 N / sqrt(1200) * 3
        assert abs(expect[0]) + abs(expect[1]) > 1.0  # the 20 deg tilt shows
    else:
        # friction = -mu Fn along the sliding direction, nothing across it
        along = np.einsum("ni,ni->n", friction, slip_s)
        np.testing.assert_allclose(along, -mu * fn, rtol=0.02)
        across = friction - along[:, None] * slip_s
        np.testing.assert_allclose(across, 0.0, atol=0.02 * mu * fn.max())
        # and in the noisy reading, within the noise
        meas_fr = measured - fn[:, None] * n_s
        m_along = np.einsum("ni,ni->n", meas_fr, slip_s).mean()
        assert m_along == pytest.approx(-mu * fn.mean(), abs=0.08)
