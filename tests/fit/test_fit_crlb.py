"""Cramér–Rao bound: closed forms, an independent finite-difference Fisher
information, the thesis-strip figures of the issue, and the noise model."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.fit import crlb, perturb_normals
from surfid.fit.primitives import Cylinder, Plane, Sphere

DEG = np.pi / 180


def test_plane_closed_form_positions_only():
    # symmetric 11 x 11 grid of spacing 10 mm in the plane z = 0.2
    g = np.linspace(-0.05, 0.05, 11)
    u, v = np.meshgrid(g, g)
    pts = np.column_stack([u.ravel(), v.ravel(), np.full(u.size, 0.2)])
    sigma = 3e-4
    b = crlb(Plane(normal=[0, 0, 1], offset=0.2), pts, sigma_d=sigma)
    n = pts.shape[0]
    # offset: mean of N distances -> sigma² / N; tilt: slope of a line fit
    # through centred abscissae -> sigma² / Σu²
    assert_allclose(b.stderr["offset"], sigma / np.sqrt(n), rtol=1e-12)
    assert_allclose(b.stderr["tilt_x"], sigma / np.sqrt(np.sum(u**2)), rtol=1e-12)
    assert_allclose(b.stderr["tilt_y"], sigma / np.sqrt(np.sum(v**2)), rtol=1e-12)
    assert_allclose(b.covariance[0, 1], 0.0, atol=1e-18)


def test_plane_closed_form_with_normals():
    g = np.linspace(-0.05, 0.05, 11)
    u, v = np.meshgrid(g, g)
    pts = np.column_stack([u.ravel(), v.ravel(), np.zeros(u.size)])
    sd, sn = 3e-4, 3 * DEG
    b = crlb(Plane(normal=[0, 0, 1], offset=0.0), pts, sigma_d=sd, sigma_n=sn)
    # each normal observes the tilt directly with variance sn²: informations add
    info = np.sum(u**2) / sd**2 + u.size / sn**2
    assert_allclose(b.stderr["tilt_x"], 1 / np.sqrt(info), rtol=1e-12)
    assert_allclose(b.stderr["offset"], sd / np.sqrt(u.size), rtol=1e-12)


def test_plane_on_a_line_tilt_unidentifiable_without_normals():
    pts = np.column_stack([np.linspace(-0.1, 0.1, 50), np.zeros(50), np.zeros(50)])
    b = crlb(Plane(normal=[0, 0, 1], offset=0.0), pts, sigma_d=1e-4)
    assert np.isinf(b.stderr["tilt_y"])
    assert np.isfinite(b.stderr["tilt_x"]) and np.isfinite(b.stderr["offset"])


def test_thesis_strip_matches_issue(synth):
    # the issue: at N = 2000 the strip's limit is about 0.02° on the axis,
    # 0.27 mm on the axis position and 0.26 mm on the radius
    truth, x, _ = synth.surface_points("thesis_strip", 2000, np.random.default_rng(0))
    g = crlb(truth, x, sigma_d=synth.SIGMA_D, sigma_n=synth.SIGMA_N).grouped_stderr()
    assert_allclose(g["axis"] / DEG, 0.02, rtol=0.1)
    assert_allclose(g["axis_position"] * 1e3, 0.27, rtol=0.1)
    assert_allclose(g["radius"] * 1e3, 0.26, rtol=0.1)


# ---------------------------------------------------------------- independent Fisher


def _frame_axes(frame):
    return frame[:3, :3], frame[:3, 3]


def _naive_model(kind, theta, frame):
    """Distance and normal functions of the documented local parametrisation."""
    r, o = _frame_axes(frame)
    if kind == "cylinder":
        a = r @ np.array([theta[0], theta[1], 1.0])
        a /= np.linalg.norm(a)
        p = o + r @ np.array([theta[2], theta[3], 0.0])

        def dist(x):
            return np.linalg.norm(np.cross(x - p, a), axis=1) - theta[4]

        def normal(x):
            w = x - p
            rad = w - np.outer(w @ a, a)
            return rad / np.linalg.norm(rad, axis=1, keepdims=True)

        return dist, normal
    c = o + r @ theta[:3]

    def dist(x):
        return np.linalg.norm(x - c, axis=1) - theta[3]

    def normal(x):
        return (x - c) / np.linalg.norm(x - c, axis=1, keepdims=True)

    return dist, normal


def _numeric_fisher(kind, theta0, frame, x, sd, sn, h=1e-6):
    k = theta0.size
    jd = np.zeros((x.shape[0], k))
    jn = np.zeros((x.shape[0], 3, k))
    for j in range(k):
        step = np.zeros(k)
        step[j] = h
        dp, np_ = _naive_model(kind, theta0 + step, frame)
        dm, nm = _naive_model(kind, theta0 - step, frame)
        jd[:, j] = (dp(x) - dm(x)) / (2 * h)
        jn[:, :, j] = (np_(x) - nm(x)) / (2 * h)
    return jd.T @ jd / sd**2 + np.einsum("nai,naj->ij", jn, jn) / sn**2


@pytest.mark.parametrize(
    "name", ["thesis_strip", "half_cylinder", "cap30", "sphere_ring"]
)
def test_fisher_matches_finite_differences(synth, name):
    truth, x, _ = synth.surface_points(name, 300, np.random.default_rng(2))
    sd, sn = synth.SIGMA_D, synth.SIGMA_N
    b = crlb(truth, x, sigma_d=sd, sigma_n=sn)
    theta0 = np.zeros(b.fisher.shape[0])
    theta0[-1] = truth.radius
    ref = _numeric_fisher(truth.kind, theta0, b.frame, x, sd, sn)
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    assert_allclose(b.fisher / scale, ref / scale, atol=1e-6)


def test_sphere_ring_needs_normals(synth):
    truth, x, _ = synth.surface_points("sphere_ring", 500, np.random.default_rng(0))
    positions_only = crlb(truth, x, sigma_d=synth.SIGMA_D)
    with_normals = crlb(truth, x, sigma_d=synth.SIGMA_D, sigma_n=synth.SIGMA_N)
    assert np.isinf(positions_only.stderr["radius"])
    assert np.isfinite(with_normals.stderr["radius"])


def test_crlb_validation():
    ball = Sphere(center=[0, 0, 0], radius=1.0)
    with pytest.raises(ValueError, match="sigma_d: expected a value > 0"):
        crlb(ball, [[1.0, 0, 0]], sigma_d=0.0)
    with pytest.raises(ValueError, match="sigma_n: expected a value > 0"):
        crlb(ball, [[1.0, 0, 0]], sigma_d=1e-3, sigma_n=-1.0)
    with pytest.raises(ValueError, match=r"frame: expected shape \(4, 4\)"):
        crlb(ball, [[1.0, 0, 0]], sigma_d=1e-3, frame=np.eye(3))


def test_perturb_normals_statistics():
    n0 = np.tile([0.0, 0.6, 0.8], (40000, 1))
    sigma = 3 * DEG
    n1 = perturb_normals(n0, sigma, rng=5)
    assert_allclose(np.linalg.norm(n1, axis=1), 1.0, atol=1e-12)
    # tangential components: two independent N(0, sigma²)
    t1 = np.array([1.0, 0.0, 0.0])
    t2 = np.array([0.0, 0.8, -0.6])
    assert_allclose(np.std(n1 @ t1), sigma, rtol=0.02)
    assert_allclose(np.std(n1 @ t2), sigma, rtol=0.02)
    # angle is Rayleigh(sigma): mean sigma sqrt(pi/2)
    ang = np.arccos(np.clip(n1 @ n0[0], -1, 1))
    assert_allclose(np.mean(ang), sigma * np.sqrt(np.pi / 2), rtol=0.02)
    same = perturb_normals(n0[:10], sigma, rng=5)
    assert_allclose(same, n1[:10], atol=0)  # same seed, same stream start


def test_cylinder_crlb_frame_default_is_model_frame(synth):
    truth, x, _ = synth.surface_points("half_cylinder", 200, np.random.default_rng(0))
    b = crlb(truth, x, sigma_d=1e-4, sigma_n=0.05)
    assert_allclose(b.frame, truth.frame(x), atol=0)
    assert isinstance(truth, Cylinder)
