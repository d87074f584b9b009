"""Model selection between kinds and sequential extraction of several surfaces."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.errors import FitError
from surfid.fit import (
    extract_surfaces,
    fit_cylinder,
    fit_plane,
    fit_surface,
    select_model,
)
from surfid.fit.primitives import Cylinder, Plane


def _board(rng, n=2000):
    """A flat 300 x 200 mm board, 0.3 mm / 3° noise."""
    pts = np.column_stack(
        [rng.uniform(-0.15, 0.15, n), rng.uniform(-0.1, 0.1, n), rng.normal(0, 3e-4, n)]
    )
    nrm = np.tile([0.0, 0.0, 1.0], (n, 1))
    return pts, nrm


def test_flat_board_is_a_plane(synth):
    rng = np.random.default_rng(0)
    pts, nrm = _board(rng)
    nob = synth.rotate_normals(nrm, synth.SIGMA_N, rng)
    kw = {"distance_threshold": synth.DIST_T, "angle_threshold": synth.ANGLE_T}
    best = fit_surface(pts, nob, rng=1, **kw)
    assert best.kind == "plane"
    # a cylinder can be forced onto the board; it must lose on evidence
    try:
        cyl = fit_cylinder(pts, nob, rng=1, **kw)
    except FitError:
        return  # even better: no cylinder hypothesis survives
    plane = fit_plane(pts, nob, rng=1, **kw)
    chosen, bics = select_model([cyl, plane], pts, nob, **kw)
    assert chosen.kind == "plane"
    assert bics["cylinder"] > bics["plane"]


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("half_cylinder", "cylinder"),
        ("cap30", "sphere"),
        ("plane_circle", "plane"),
        ("thesis_strip", "cylinder"),
        ("sphere_ring", "sphere"),
    ],
)
def test_kind_is_chosen_on_evidence(synth, name, kind):
    case = synth.make_case(name, 2000, seed=21, outlier_fraction=0.2)
    fit = fit_surface(
        case.points,
        case.normals,
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
        rng=0,
    )
    assert fit.kind == kind


def test_kind_results_do_not_depend_on_other_kinds(synth):
    case = synth.make_case("hemisphere", 1500, seed=2)
    kw = {
        "distance_threshold": synth.DIST_T,
        "angle_threshold": synth.ANGLE_T,
        "rng": 8,
    }
    alone = fit_surface(case.points, case.normals, ["sphere"], **kw)
    together = fit_surface(
        case.points, case.normals, ["plane", "cylinder", "sphere"], **kw
    )
    assert alone.model == together.model


def test_fit_surface_errors():
    pts = np.zeros((30, 3))
    nrm = np.tile([0, 0, 1.0], (30, 1))
    with pytest.raises(ValueError, match="kinds: expected a non-empty subset"):
        fit_surface(pts, nrm, ["torus"], distance_threshold=1e-3, angle_threshold=0.1)
    with pytest.raises(FitError, match="no surface could be fitted; cylinder: "):
        fit_surface(
            pts + np.arange(30)[:, None] * [1.0, 0, 0],
            nrm,
            ["cylinder"],
            distance_threshold=1e-3,
            angle_threshold=0.1,
            max_trials=50,
        )


def _scene(rng, synth):
    """Two planes meeting at an edge (a box corner) plus a cylinder nearby,
    with 10 % uniform outliers."""
    n = 1500
    top = np.column_stack(
        [rng.uniform(0, 0.2, n), rng.uniform(0, 0.2, n), np.full(n, 0.1)]
    )
    side = np.column_stack(
        [np.full(n, 0.2), rng.uniform(0, 0.2, n), rng.uniform(0, 0.1, n)]
    )
    t = rng.uniform(0, 2 * np.pi, n)
    cyl_n = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
    cyl = (
        np.array([0.4, 0.1, 0.0])
        + 0.04 * cyl_n
        + np.c_[np.zeros((n, 2)), rng.uniform(0, 0.15, n)]
    )
    pts = np.vstack([top, side, cyl])
    nrm = np.vstack([np.tile([0, 0, 1.0], (n, 1)), np.tile([1.0, 0, 0], (n, 1)), cyl_n])
    label = np.repeat([0, 1, 2], n)
    pts = pts + rng.normal(0, synth.SIGMA_D, pts.shape)
    nrm = synth.rotate_normals(nrm, synth.SIGMA_N, rng)
    k = 450
    lo, hi = pts.min(0), pts.max(0)
    out_n = rng.normal(size=(k, 3))
    pts = np.vstack([pts, rng.uniform(lo, hi, (k, 3))])
    nrm = np.vstack([nrm, out_n / np.linalg.norm(out_n, axis=1, keepdims=True)])
    label = np.r_[label, np.full(k, -1)]
    truths = [
        Plane(normal=[0, 0, 1], offset=0.1),
        Plane(normal=[1, 0, 0], offset=0.2),
        Cylinder(axis_point=[0.4, 0.1, 0], axis_direction=[0, 0, 1], radius=0.04),
    ]
    return pts, nrm, label, truths


def test_extract_two_planes_and_a_cylinder(synth):
    rng = np.random.default_rng(4)
    pts, nrm, label, truths = _scene(rng, synth)
    fits = extract_surfaces(
        pts,
        nrm,
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
        rng=0,
        min_inliers=100,
    )
    assert sorted(f.kind for f in fits) == ["cylinder", "plane", "plane"]
    used = np.zeros(len(pts), int)
    for f in fits:
        used += f.inliers
        # which truth is it? the one whose points it holds most
        lab = np.bincount(label[f.inliers] + 1, minlength=4)[1:]
        j = int(np.argmax(lab))
        truth = truths[j]
        assert f.kind == truth.kind
        assert lab[j] >= 0.995 * 1500  # recall
        assert f.n_inliers - lab[j] <= 15  # few outliers taken
        clean = truth.project(pts[label == j])
        assert np.max(np.abs(f.model.signed_distance(clean))) < 3 * synth.SIGMA_D
        if truth.kind == "cylinder":
            assert_allclose(f.model.radius, 0.04, atol=5 * f.stderr["radius"])
    assert used.max() == 1  # disjoint masks


def test_connectivity_splits_coplanar_patches(synth):
    # two coplanar patches 0.3 m apart are two surfaces
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(0, 0.1, (400, 2)), np.zeros(400)])
    b = a + np.array([0.4, 0.0, 0.0])
    pts = np.vstack([a, b]) + rng.normal(0, 3e-4, (800, 3))
    nrm = synth.rotate_normals(np.tile([0, 0, 1.0], (800, 1)), synth.SIGMA_N, rng)
    fits = extract_surfaces(
        pts,
        nrm,
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
        kinds=["plane"],
        rng=0,
        connectivity_radius=0.02,
    )
    assert [f.n_inliers for f in fits] == [400, 400]
    assert not np.any(fits[0].inliers & fits[1].inliers)
