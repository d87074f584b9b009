"""Refinement: it minimises the stated geometric objective, uses the normals
where positions cannot decide, reports uncertainty and coverage flags."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.errors import FitError
from surfid.fit import SurfaceFit, crlb, refine
from surfid.fit.primitives import Cylinder, Plane, Sphere

DEG = np.pi / 180


def _perturbed(model, rng):
    if isinstance(model, Plane):
        n = model.normal + rng.normal(0, 0.02, 3)
        return Plane(normal=n, offset=model.offset + 0.002)
    if isinstance(model, Cylinder):
        return Cylinder(
            axis_point=model.axis_point + rng.normal(0, 0.003, 3),
            axis_direction=model.axis_direction + rng.normal(0, 0.02, 3),
            radius=model.radius * 1.02,
        )
    return Sphere(
        center=model.center + rng.normal(0, 0.003, 3), radius=model.radius * 0.98
    )


def _objective(kind, params, x, n, sd, sn):
    """The documented cost, written from scratch: true orthogonal distances
    and normal deviations."""
    if kind == "cylinder":
        p, a, r = params[:3], params[3:6] / np.linalg.norm(params[3:6]), params[6]
        w = x - p
        rad = w - np.outer(w @ a, a)
        h = np.linalg.norm(rad, axis=1)
        d, m = h - r, rad / h[:, None]
    else:
        c, r = params[:3], params[3]
        g = np.linalg.norm(x - c, axis=1)
        d, m = g - r, (x - c) / g[:, None]
    return np.sum(d**2) / sd**2 + np.sum((n - m) ** 2) / sn**2


@pytest.mark.parametrize(
    "name", ["thesis_strip", "cap30", "sphere_ring", "half_cylinder"]
)
def test_optimum_of_the_geometric_objective(synth, name):
    case = synth.make_case(name, 1500, seed=3)
    start = _perturbed(case.truth, np.random.default_rng(0))
    fit = refine(
        case.points,
        case.normals,
        start,
        distance_threshold=3 * synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
        reclassify=False,
        inliers=np.ones(1500, bool),
    )
    x, n = case.points, case.normals
    m = fit.model
    if m.kind == "cylinder":
        p = np.r_[m.axis_point, m.axis_direction, m.radius]
    else:
        p = np.r_[m.center, m.radius]
    f0 = _objective(m.kind, p, x, n, fit.sigma_d, fit.sigma_n)
    # no coordinate step of 1e-3 standard errors lowers the cost by more than
    # the quadratic term (a minimum of the objective, not of a surrogate)
    scales = np.r_[np.full(3, 1e-6), np.full(len(p) - 4, 1e-6), 1e-6]
    for j in range(len(p)):
        for sgn in (-1, 1):
            q = p.copy()
            q[j] += sgn * scales[j]
            assert (
                _objective(m.kind, q, x, n, fit.sigma_d, fit.sigma_n) >= f0 - 1e-6 * f0
            )


def test_radius_unbiased_on_a_short_arc(synth):
    # a 40° arc of a 400 mm cylinder with 1 mm noise: algebraic (Kåsa-type)
    # fits shrink the radius by several mm here; the geometric fit must not
    rng = np.random.default_rng(0)
    errs = []
    truth = Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 0, 1], radius=0.4)
    for seed in range(20):
        rng = np.random.default_rng(seed)
        t = rng.uniform(-20 * DEG, 20 * DEG, 1500)
        z = rng.uniform(-0.1, 0.1, 1500)
        nrm = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)])
        pts = 0.4 * nrm + np.c_[np.zeros((1500, 2)), z] + rng.normal(0, 1e-3, (1500, 3))
        nob = synth.rotate_normals(nrm, synth.SIGMA_N, rng)
        fit = refine(
            pts,
            nob,
            Cylinder(axis_point=[0.01, 0, 0], axis_direction=[0, 0.01, 1], radius=0.39),
            distance_threshold=5e-3,
            angle_threshold=synth.ANGLE_T,
        )
        errs.append((fit.model.radius - truth.radius) / fit.stderr["radius"])
    assert abs(np.mean(errs)) < 3 / np.sqrt(20) + 0.3


def test_sphere_ring_is_found_through_normals(synth):
    case = synth.make_case("sphere_ring", 2000, seed=1)
    start = _perturbed(case.truth, np.random.default_rng(1))
    fit = refine(
        case.points,
        case.normals,
        start,
        distance_threshold=synth.DIST_T * 10,
        angle_threshold=synth.ANGLE_T * 2,
    )
    b = crlb(case.truth, case.clean, sigma_d=synth.SIGMA_D, sigma_n=synth.SIGMA_N)
    err = synth.local_errors("sphere", fit.model, case.truth, b.frame)
    assert np.all(np.abs(err) < 4.5 * np.sqrt(np.diag(b.covariance)))
    assert {"center_z", "radius"} <= set(fit.poorly_determined)


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("plane_patch", set()),
        ("plane_circle", set()),
        ("half_cylinder", set()),
        ("hemisphere", set()),
        ("thesis_strip", {"shift_x", "radius"}),
        ("cap30", {"center_z", "radius"}),
        ("sphere_ring", {"center_z", "radius"}),
    ],
)
def test_partial_coverage_flags(synth, name, expected):
    case = synth.make_case(name, 2000, seed=5)
    fit = refine(
        case.points,
        case.normals,
        case.truth,
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
    )
    assert expected <= set(fit.poorly_determined)
    if not expected:
        assert fit.poorly_determined == ()


def test_small_plane_patch_is_known_through_normals():
    # a 4 mm patch: the tilt comes from the normals, not the positions
    rng = np.random.default_rng(0)
    pts = np.column_stack(
        [rng.uniform(-2e-3, 2e-3, (500, 2)), rng.normal(0, 3e-4, 500)]
    )
    nrm = np.tile([0.0, 0.0, 1.0], (500, 1)) + rng.normal(0, 0.05, (500, 3))
    fit = refine(
        pts,
        nrm,
        Plane(normal=[0, 0, 1], offset=0.0),
        distance_threshold=1.2e-3,
        angle_threshold=0.25,
    )
    assert {"tilt_x", "tilt_y"} <= set(fit.poorly_determined)
    assert "offset" not in fit.poorly_determined


def test_surface_fit_fields_and_units(synth):
    case = synth.make_case("half_cylinder", 1000, seed=0)
    fit = refine(
        case.points,
        case.normals,
        case.truth,
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
    )
    assert isinstance(fit, SurfaceFit) and fit.kind == "cylinder"
    assert fit.param_names == ("tilt_x", "tilt_y", "shift_x", "shift_y", "radius")
    assert fit.covariance.shape == (5, 5) and fit.frame.shape == (4, 4)
    assert fit.n_inliers == int(fit.inliers.sum())
    assert_allclose(fit.sigma_d, synth.SIGMA_D, rtol=0.1)
    assert_allclose(fit.sigma_n, synth.SIGMA_N, rtol=0.1)
    assert_allclose(fit.rms_m, synth.SIGMA_D, rtol=0.1)
    # RMS angle of Rayleigh(sigma) is sqrt(2) sigma
    assert_allclose(fit.normal_rms_rad, np.sqrt(2) * synth.SIGMA_N, rtol=0.1)
    shown = fit.stderr_mm_deg()
    assert_allclose(shown["radius_mm"], fit.stderr["radius"] * 1e3, rtol=1e-12)
    assert_allclose(shown["tilt_x_deg"], fit.stderr["tilt_x"] / DEG, rtol=1e-12)
    assert_allclose(fit.extent["angle"], np.pi, atol=0.02)
    assert_allclose(fit.extent["length"], 0.2, atol=0.005)
    assert fit.params["radius"] == fit.model.radius
    assert set(fit.grouped_stderr()) == {"axis", "axis_position", "radius"}
    with pytest.raises(TypeError):
        fit.params["radius"] = 1.0  # read-only mapping
    with pytest.raises(ValueError):
        fit.inliers[0] = False


def test_too_few_inliers():
    pts = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0], [1.0, 1.0, 0.5]])
    nrm = np.tile([0, 0, 1.0], (4, 1))
    with pytest.raises(
        FitError, match="plane refinement: 3 inliers of 4 points, need at least 6"
    ):
        refine(
            pts,
            nrm,
            Plane(normal=[0, 0, 1], offset=0.0),
            distance_threshold=1e-3,
            angle_threshold=0.1,
        )


def test_cylinder_on_flat_data_diverges_with_fit_error():
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.1, 0.1, (800, 2)), rng.normal(0, 3e-4, 800)])
    nrm = np.tile([0, 0, 1.0], (800, 1)) + rng.normal(0, 0.05, (800, 3))
    start = Cylinder(axis_point=[0, 0, -2.0], axis_direction=[1, 0, 0], radius=2.0)
    with pytest.raises(FitError, match="cylinder refinement diverged: radius"):
        refine(
            pts,
            nrm,
            start,
            distance_threshold=1.2e-3,
            angle_threshold=0.25,
            max_radius=10.0,
        )


def test_fixed_sigmas_are_used(synth):
    case = synth.make_case("plane_patch", 500, seed=0)
    fit = refine(
        case.points,
        case.normals,
        case.truth,
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
        sigma_d=1e-3,
        sigma_n=0.1,
    )
    assert (fit.sigma_d, fit.sigma_n) == (1e-3, 0.1)
    # the covariance still follows the observed residuals (sandwich form)
    free = refine(
        case.points,
        case.normals,
        case.truth,
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
    )
    assert_allclose(fit.stderr["offset"], free.stderr["offset"], rtol=0.2)
