"""The consistency test of normals against points (surfid.fit.consistency).

Reference values come from the design, not from the code: under consistency
the statistic is χ² with as many degrees of freedom as directions both points
and normals fix (plane 2, cylinder 4, sphere 3) and the test has size 1 %;
normals leaning a few degrees along one sliding direction (friction left in a
force normal), or estimated by PCA from a one-sided scan of a thin cylinder,
pull the fit far beyond its stderr (shown here with the test switched off),
and after the correction the truth lies within 2 widened standard errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from surfid.fit import fit_cylinder, fit_sphere, local_parameters, perturb_normals, refine
from surfid.fit.primitives import Cylinder, Plane, Sphere

DEG = math.pi / 180.0
SD = 3e-4  # [m]


def _tilt(nrm, direction, angle):
    """Normals turned by ``angle`` towards ``direction`` (made tangent)."""
    t = direction - np.sum(direction * nrm, axis=1)[:, None] * nrm
    t /= np.linalg.norm(t, axis=1)[:, None]
    return math.cos(angle) * nrm + math.sin(angle) * t


def cylinder_arc(rng, n=1500, alpha=0.0, sn=1.0):
    """90° of a r = 40 mm cylinder (axis z), 60 mm long; normals tilted by
    ``alpha`` [deg] along the circumference (sliding around the axis)."""
    phi = rng.uniform(-45 * DEG, 45 * DEG, n)
    z = rng.uniform(-0.03, 0.03, n)
    nrm = np.column_stack([np.cos(phi), np.sin(phi), np.zeros(n)])
    pts = 0.04 * nrm + np.column_stack([np.zeros(n), np.zeros(n), z])
    tangent = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros(n)])
    obs = perturb_normals(_tilt(nrm, tangent, alpha * DEG), sn * DEG, rng)
    truth = Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 0, 1], radius=0.04)
    return truth, pts + rng.normal(0.0, SD, pts.shape), obs


def sphere_cap(rng, n=1500, alpha=0.0, sn=1.0):
    """A 10° cap of a 250 mm sphere (a 87 mm patch); normals tilted by
    ``alpha`` [deg] along base x (one-way raster lines)."""
    th = np.arccos(rng.uniform(math.cos(10 * DEG), 1.0, n))
    ph = rng.uniform(0.0, 2 * math.pi, n)
    nrm = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    obs = perturb_normals(_tilt(nrm, np.array([1.0, 0.0, 0.0]), alpha * DEG), sn * DEG, rng)
    truth = Sphere(center=[0, 0, 0], radius=0.25)
    return truth, 0.25 * nrm + rng.normal(0.0, SD, (n, 3)), obs


def plane_patch(rng, n=1500, alpha=0.0, sn=3.0):
    xy = rng.uniform(-0.1, 0.1, (n, 2))
    pts = np.column_stack([xy, rng.normal(0.0, SD, n)])
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1))
    obs = perturb_normals(_tilt(nrm, np.array([1.0, 0.0, 0.0]), alpha * DEG), sn * DEG, rng)
    return Plane(normal=[0, 0, 1], offset=0.0), pts, obs


def pca_cylinder(rng):
    """A r = 30 mm cylinder (axis z) scanned from +x over 120° on a 1.5 mm grid,
    0.5 mm noise along the viewing ray, normals by PCA of 30 neighbours
    (as a stereo scan's normals are estimated from its points)."""
    from scipy.spatial import cKDTree

    r, step = 0.03, 1.5e-3
    ys = np.arange(-r * math.sin(60 * DEG), r * math.sin(60 * DEG), step)
    zs = np.arange(-0.04, 0.04, step)
    y, z = (a.ravel() for a in np.meshgrid(ys, zs))
    pts = np.column_stack([np.sqrt(r * r - y * y), y, z])
    pts[:, 0] += rng.normal(0.0, 5e-4, y.size)
    _, idx = cKDTree(pts).query(pts, k=30)
    nb = pts[idx] - pts[idx].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))
    nrm = vec[:, :, 0] * np.sign(vec[:, 0, 0])[:, None]  # towards the viewer (+x)
    return Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 0, 1], radius=r), pts, nrm


def _z(fit, truth):
    err = local_parameters(fit.model, fit.frame) - local_parameters(truth, fit.frame)
    return err / np.array([fit.stderr[k] for k in fit.param_names])


FITTERS = {"cylinder": fit_cylinder, "sphere": fit_sphere}


@pytest.mark.parametrize("make, dof", [(plane_patch, 2), (cylinder_arc, 4), (sphere_cap, 3)])
def test_consistent_normals_are_left_alone(make, dof):
    """Unbiased normals: flagged in about 1 % of the seeds, T ~ χ²(dof); an
    unflagged fit is the plain points+normals fit, bit for bit."""
    from surfid.fit.consistency import normals_consistency

    kw = {"distance_threshold": 4 * SD, "angle_threshold": 25 * DEG}
    stats, flagged = [], 0
    for seed in range(120):
        truth, pts, nrm = make(np.random.default_rng(seed), n=300)
        plain = refine(pts, nrm, truth, check_normals=False, **kw)
        inl = plain.inliers
        check = normals_consistency(plain.model, pts[inl], nrm[inl], np.ones(plain.n_inliers),
                                    plain.sigma_d, plain.sigma_n)
        assert check.dof == dof
        stats.append(check.statistic)
        flagged += check.flagged
        if seed < 10 and not check.flagged:  # what refine does with the check on
            fit = refine(pts, nrm, truth, **kw)
            assert not fit.normals_check.flagged
            assert fit.normals_check.statistic == pytest.approx(check.statistic, rel=1e-9)
            assert np.array_equal(fit.covariance, plain.covariance)
            assert dict(fit.stderr) == dict(plain.stderr)
            assert np.array_equal(local_parameters(fit.model, plain.frame),
                                  local_parameters(plain.model, plain.frame))
    assert flagged <= 4, flagged  # 120 seeds at 1 %: P(more than 4) ~ 0.8 %
    # mean of χ²(dof) is dof (the autocorrelation estimate of white noise is ~1.03)
    assert 0.8 * dof <= np.mean(stats) <= 1.15 * dof, np.mean(stats)


@pytest.mark.parametrize("make, alpha", [(cylinder_arc, 3.0), (cylinder_arc, 8.0),
                                         (sphere_cap, 5.0)])
def test_friction_like_tilt_is_detected_and_covered(make, alpha):
    """Normals leaning 3-8° along one sliding direction pull the axis or the
    centre by many stderr; the test flags every seed, and after the
    correction the radius error is within 2.5 widened stderr in >= 95 % of
    the seeds (an ideal estimator: 98.8 %; within 2, 95.4 %, which 20 seeds
    cannot tell from 95 %) with RMS(error / stderr) <= 1.4, and every
    parameter within 3 in >= 90 % (ideal: 98.7 % with 5 parameters)."""
    before, radius_ok, all_ok, zr = [], 0, 0, []
    seeds = 20
    kw = {"distance_threshold": 4e-3, "angle_threshold": 25 * DEG}
    for seed in range(seeds):
        truth, pts, nrm = make(np.random.default_rng(100 + seed), n=1000, alpha=alpha)
        if seed == 0:  # the whole chain once: RANSAC, refine, check
            fit = FITTERS[truth.kind](pts, nrm, rng=seed, **kw)
        else:
            fit = refine(pts, nrm, truth, **kw)
        assert fit.normals_check.flagged, (seed, fit.normals_check)
        plain = refine(pts, nrm, fit.model, check_normals=False, **kw)
        before.append(np.max(np.abs(_z(plain, truth))))
        z = _z(fit, truth)
        zr.append(z[fit.param_names.index("radius")])
        radius_ok += abs(zr[-1]) <= 2.5
        all_ok += np.max(np.abs(z)) <= 3.0
    assert np.median(before) > 5.0, before  # the problem is real
    assert radius_ok >= 0.95 * seeds, zr
    assert np.sqrt(np.mean(np.square(zr))) <= 1.4, zr
    assert all_ok >= 0.9 * seeds, all_ok


def test_pca_normals_of_a_thin_cylinder_do_not_pull_the_radius():
    """PCA normals of a one-sided scan lean near the edges of the arc: the
    points+normals radius comes out ~0.45 mm (12 stderr) too large, as on
    PCL's mug scan. Flagged, and then within 2.5 stderr of the truth."""
    errs_plain, z_after = [], []
    for seed in range(6):
        truth, pts, nrm = pca_cylinder(np.random.default_rng(seed))
        fit = fit_cylinder(pts, nrm, distance_threshold=3e-3, angle_threshold=25 * DEG,
                           rng=seed)
        plain = refine(pts, nrm, fit.model, distance_threshold=3e-3,
                       angle_threshold=25 * DEG, check_normals=False)
        errs_plain.append(_z(plain, truth)[4])
        assert fit.normals_check.flagged
        assert fit.normals_check.dof == 4
        z_after.append(_z(fit, truth)[4])
        assert fit.stderr["radius"] > plain.stderr["radius"]
    assert np.min(errs_plain) > 5.0, errs_plain
    assert np.max(np.abs(z_after)) <= 2.5, z_after


def test_a_swirl_pulls_nothing_and_is_not_flagged():
    """Normals leaning along a rotating direction (a spiral path) on a cap do not
    move the centre (by symmetry): consistent in the sense of the test."""
    flagged = 0
    for seed in range(20):
        rng = np.random.default_rng(seed)
        th = np.arccos(rng.uniform(math.cos(10 * DEG), 1.0, 800))
        ph = rng.uniform(0.0, 2 * math.pi, 800)
        nrm = np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        swirl = np.column_stack([-np.sin(ph), np.cos(ph), np.zeros(800)])
        obs = perturb_normals(_tilt(nrm, swirl, 5 * DEG), DEG, rng)
        truth = Sphere(center=[0, 0, 0], radius=0.25)
        fit = refine(0.25 * nrm + rng.normal(0, SD, (800, 3)), obs, truth,
                     distance_threshold=4e-3, angle_threshold=25 * DEG)
        flagged += fit.normals_check.flagged
    assert flagged <= 2


def test_normals_check_record_and_switches():
    """The record says what was done; check_normals=False and a given sigma_n skip it."""
    rng = np.random.default_rng(7)
    truth, pts, nrm = sphere_cap(rng, alpha=6.0)
    kw = {"distance_threshold": 4e-3, "angle_threshold": 25 * DEG}
    fit = refine(pts, nrm, truth, **kw)
    c = fit.normals_check
    assert c.flagged and c.sigma_n_factor > 1.0 and c.p_value < 0.01
    assert c.statistic_after == pytest.approx(c.dof, rel=0.05)
    d = c.to_dict()
    assert set(d["shift"]) == set(fit.param_names) == set(d["stderr_before"])
    text = c.describe()
    assert "disagree" in text and "down-weighted" in text and "center_x" in text
    assert refine(pts, nrm, truth, check_normals=False, **kw).normals_check is None
    assert refine(pts, nrm, truth, sigma_d=SD, sigma_n=DEG, **kw).normals_check is None
    assert refine(pts, nrm, truth, sigma_d=SD, sigma_n=DEG, check_normals=True,
                  **kw).normals_check.flagged


def test_chi2_survival_function_matches_scipy():
    from scipy.stats import chi2

    from surfid.fit.consistency import _chi2_sf

    for dof in range(1, 7):
        for x in (0.0, 0.3, 1.0, 4.0, 11.3, 40.0, 300.0):
            assert _chi2_sf(x, dof) == pytest.approx(chi2.sf(x, dof), rel=1e-12, abs=1e-300)


def test_a_modelled_common_tilt_is_allowed_for():
    """Normals all turned by one common 2° rotation (as a sensor offset turns
    force normals) fail the plain test; given the covariance such a tilt
    (prior 2° per axis) adds to the estimate, computed here by refitting
    perturbed normals, they pass it; without it they do not."""
    from surfid.fit.consistency import recheck_with_systematic

    def rotation_matrix(axis, angle):  # Rodrigues
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k

    rng = np.random.default_rng(3)
    truth, pts, nrm = sphere_cap(rng, n=1500)
    turned = nrm @ rotation_matrix([1.0, 0.0, 0.0], 2 * DEG).T
    kw = {"distance_threshold": 4e-3, "angle_threshold": 25 * DEG}
    plain = refine(pts, turned, truth, check_normals=False, **kw)
    assert refine(pts, turned, truth, **kw).normals_check.flagged
    fixed = {"sigma_d": plain.sigma_d, "sigma_n": plain.sigma_n, "reclassify": False,
             "check_normals": False, **kw}
    base = local_parameters(plain.model, plain.frame)
    cov = np.zeros((4, 4))
    for axis in np.eye(3)[:2]:  # the tilt's prior: 2° about x and about y
        tilted = turned @ rotation_matrix(axis, 1e-3).T
        jac = (local_parameters(refine(pts, tilted, plain.model, **fixed).model, plain.frame)
               - base) / 1e-3
        cov += (2 * DEG) ** 2 * np.outer(jac, jac)
    args = (plain.model, pts, turned, np.ones(pts.shape[0]), plain.sigma_d, plain.sigma_n)
    tau = plain.normals_check.tau if plain.normals_check else 1.0
    assert not recheck_with_systematic(*args, cov, tau=tau).flagged
    assert recheck_with_systematic(*args, np.zeros((4, 4)), tau=tau).flagged


def test_correlated_order_uses_the_effective_sample_size():
    """Points and normals with errors correlated along the path (both smoothed
    over ~25 samples, as filtered contact forces are) but consistent: the
    stated covariance assumes independence, so outside correlated_order()
    the normals are found to pull the fit beyond it in most seeds; inside,
    with the effective sample size, in few."""
    from surfid.fit.consistency import correlated_order

    kernel = np.ones(25) / 5.0  # sum of squares 1: the noise level is kept
    outside = inside = 0
    seeds = 20
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        s = np.linspace(0.0, 1.0, 1500)
        phi = 0.7 * np.sin(2 * np.pi * s)  # an arc of a r = 50 mm cylinder, to and fro
        z = 0.03 * np.sin(6 * np.pi * s)
        nrm = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(s)])
        smooth = lambda e: np.convolve(e, kernel, "same")  # noqa: E731
        pts = 0.05 * nrm + np.column_stack([np.zeros_like(s), np.zeros_like(s), z])
        pts = pts + 3e-4 * np.column_stack([smooth(rng.normal(size=s.size)) for _ in range(3)])
        rot = np.column_stack([smooth(rng.normal(size=s.size)) for _ in range(3)]) * DEG
        obs = nrm + np.cross(rot, nrm)
        truth = Cylinder(axis_point=[0, 0, 0], axis_direction=[0, 0, 1], radius=0.05)
        kw = {"distance_threshold": 4e-3, "angle_threshold": 25 * DEG}
        outside += refine(pts, obs, truth, **kw).normals_check.flagged
        with correlated_order():
            check = refine(pts, obs, truth, **kw).normals_check
        assert check.tau > 5.0
        inside += check.flagged
    assert outside >= 0.5 * seeds, outside
    assert inside <= 2, inside
