"""Synthetic probing logs for the report, pipeline and CLI tests.

:func:`synthetic_log` builds a :class:`~surfid.io.records.ProbeLog` without the
simulator: tip-ball centres on a known surface (offset by the tip radius),
the tool axis along the inward normal, inverse kinematics for the joints and
the sensor reading of a 4 N contact plus gravity (zeroed at the reset pose)
with noise. It is independent of :mod:`surfid.sim`.
"""

from __future__ import annotations

import numpy as np

from surfid.fit.primitives import Cylinder, Plane, Sphere


def _surface_path(kind: str, n: int, start_tcp: np.ndarray):
    """Contact points and outward normals along a wavy path on a surface."""
    s = np.linspace(0.0, 1.0, n)
    if kind == "plane":
        # plane facing the robot (normal -y) 100 mm in front of the start TCP
        model = Plane.from_point_normal(start_tcp + np.array([0.0, 0.1, 0.0]), [0.0, -1.0, 0.0])
        u = 0.15 * np.cos(2 * np.pi * s)
        v = 0.12 * np.sin(2 * np.pi * s) + 0.03 * np.sin(6 * np.pi * s)
        p = start_tcp + np.column_stack([u, np.full(n, 0.1), v])
        normals = np.tile([0.0, -1.0, 0.0], (n, 1))
        return model, p, normals
    if kind == "cylinder":
        axis_point = start_tcp + np.array([0.0, 0.5, 0.0])
        model = Cylinder(axis_point=axis_point, axis_direction=[1.0, 0.0, 0.0], radius=0.4)
        ang = 0.35 * np.sin(2 * np.pi * s)  # angle from -y towards +z
        x = 0.15 * np.cos(2 * np.pi * s) + 0.04 * np.sin(4 * np.pi * s)
        normals = np.column_stack([np.zeros(n), -np.cos(ang), np.sin(ang)])
        p = axis_point + np.column_stack([x, np.zeros(n), np.zeros(n)]) + 0.4 * normals
        return model, p, normals
    if kind == "sphere":
        center = start_tcp + np.array([0.0, 0.35, 0.0])
        model = Sphere(center=center, radius=0.25)
        a = 0.5 * np.cos(2 * np.pi * s)
        b = 0.4 * np.sin(2 * np.pi * s)
        normals = np.column_stack([np.sin(a) * np.cos(b), -np.cos(a) * np.cos(b), np.sin(b)])
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        return model, center + 0.25 * normals, normals
    raise ValueError(kind)


def synthetic_log(robot, kind: str = "plane", *, duration: float = 12.0, rate: float = 100.0,
                  force: float = 4.0, noise_n: float = 0.3, seed: int = 0,
                  free_air: float = 1.0, q_noise: float = 2e-5):
    """A ProbeLog of probing ``kind`` at a constant force, with free air at both ends.

    Returns
    -------
    log : ProbeLog
    truth : Plane, Cylinder or Sphere
    """
    from surfid.io.records import ProbeLog
    from surfid.robot import forward_kinematics, inverse_kinematics
    from surfid.robot.kinematics import tcp2sensor
    from surfid.wrench.gravity import gravity_wrench, reset_wrench

    rng = np.random.default_rng(seed)
    q_start = np.radians([0.0, 0.0, 0.0, 90.0, 90.0, 0.0])
    start_tcp = forward_kinematics(robot, q_start, "tcp")[:3, 3]
    n = int(duration * rate)
    n_free = int(free_air * rate)
    t = np.arange(n) / rate
    m = n - 2 * n_free
    model, p, normals = _surface_path(kind, m, start_tcp)
    tip_r = robot.tool.tip_radius
    comp = force / robot.tool.spring_constant
    centres = p + tip_r * normals
    # tool z_S along the inward normal; x_S roughly along base x
    z = -normals
    x = np.cross([0.0, 0.0, 1.0], z)
    bad = np.linalg.norm(x, axis=1) < 1e-6
    x[bad] = [1.0, 0.0, 0.0]
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    s2b = np.tile(np.eye(4), (m, 1, 1))
    s2b[:, :3, 0], s2b[:, :3, 1], s2b[:, :3, 2] = x, y, z
    t2s = tcp2sensor(robot, comp)
    s2b[:, :3, 3] = centres - (s2b[:, :3, :3] @ t2s[:3, 3])
    flange = s2b @ np.linalg.inv(robot.sensor.sensor2flange())
    res = inverse_kinematics(robot, flange)
    q_contact, ok, _ = res.select(seed=q_start, require_limits=False)
    assert np.all(ok), "synthetic path not reachable"
    # free air: lift off 30 mm along the normal at both ends
    lift = np.linspace(0.03, 0.0, n_free)
    q = np.empty((n, 6))
    q[n_free:n - n_free] = q_contact
    for idx, j, d in ((np.arange(n_free), 0, lift),
                      (np.arange(n - n_free, n), m - 1, lift[::-1])):
        f = np.tile(flange[j], (n_free, 1, 1))
        f[:, :3, 3] += d[:, None] * normals[j]
        qq, _ok2, _ = inverse_kinematics(robot, f).select(seed=q_contact[j], require_limits=False)
        q[idx] = qq
    contact_s = np.zeros((n, 6))
    contact_s[n_free:n - n_free, 2] = -force
    w = contact_s + gravity_wrench(robot, q) - reset_wrench(robot)
    w[:, :3] += rng.normal(0.0, noise_n, (n, 3))
    q = q + rng.normal(0.0, q_noise, q.shape)
    w[:, 3:] += rng.normal(0.0, noise_n * 0.02, (n, 3))
    log = ProbeLog(t=t, q=q, wrench=w, source=f"synthetic-{kind}", format="synthetic",
                   robot=robot.name)
    return log, model




def write_synthetic(path, robot, kind: str = "plane", **kwargs):
    """Write :func:`synthetic_log` as an Exc_handler text log; return the truth."""
    from surfid.io import write_log

    log, truth = synthetic_log(robot, kind, **kwargs)
    write_log(log, path, robot, format="exc")
    return truth
