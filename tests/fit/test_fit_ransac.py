"""RANSAC with normals: recovery, separate thresholds, degenerate samples,
errors and determinism."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from surfid.errors import FitError
from surfid.fit import RansacResult, ransac
from surfid.fit.primitives import Plane


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("plane_patch", "plane"),
        ("half_cylinder", "cylinder"),
        ("hemisphere", "sphere"),
        ("thesis_strip", "cylinder"),
        ("sphere_ring", "sphere"),
    ],
)
def test_recovers_planted_surface(synth, name, kind):
    case = synth.make_case(name, 2000, seed=11, outlier_fraction=0.3)
    res = ransac(
        case.points,
        case.normals,
        kind,
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
        rng=3,
    )
    assert isinstance(res, RansacResult) and res.model.kind == kind
    recall = np.mean(res.inliers[case.is_inlier])
    false_rate = np.mean(res.inliers[~case.is_inlier])
    assert recall >= 0.99
    assert false_rate <= 0.01
    assert res.n_trials >= 1 and 0 <= res.n_degenerate <= res.n_trials
    assert res.rms < synth.DIST_T
    # the hypothesis is already close to the truth (within a few thresholds)
    dist = np.abs(case.truth.signed_distance(res.model.project(case.clean)))
    assert dist.max() < 2 * synth.DIST_T


def test_distance_and_angle_thresholds_are_separate():
    # 100 good points, 50 at the right place with wrong normals, 50 with the
    # right normal but 5 mm off the plane
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.1, 0.1, (200, 2))
    pts = np.column_stack([xy, np.zeros(200)])
    nrm = np.tile([0.0, 0.0, 1.0], (200, 1))
    nrm[100:150] = [np.sin(0.5), 0.0, np.cos(0.5)]  # 28.6° off
    pts[150:, 2] = 0.005
    res = ransac(pts, nrm, "plane", distance_threshold=1e-3, angle_threshold=0.2, rng=0)
    assert res.inliers[:100].all()
    assert not res.inliers[100:].any()


def test_degenerate_samples_are_counted():
    # all normals parallel: no two-point cylinder sample is usable
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.1, 0.1, (500, 2)), np.zeros(500)])
    nrm = np.tile([0.0, 0.0, 1.0], (500, 1))
    with pytest.raises(
        FitError,
        match=r"cylinder RANSAC: best model has 0 inliers of 500 "
        r"scored points, need at least 10 \(100 trials, 100 degenerate\)",
    ):
        ransac(
            pts,
            nrm,
            "cylinder",
            distance_threshold=1e-3,
            angle_threshold=0.1,
            max_trials=100,
            rng=0,
        )


def test_too_few_points():
    with pytest.raises(FitError, match="sphere RANSAC: 5 points, need at least 10"):
        ransac(
            np.zeros((5, 3)),
            np.tile([0, 0, 1.0], (5, 1)),
            "sphere",
            distance_threshold=1e-3,
            angle_threshold=0.1,
        )


def test_input_errors():
    pts = np.zeros((20, 3))
    nrm = np.tile([0, 0, 1.0], (20, 1))
    kw = {"distance_threshold": 1e-3, "angle_threshold": 0.1}
    with pytest.raises(ValueError, match="kind: expected one of"):
        ransac(pts, nrm, "cone", **kw)
    with pytest.raises(ValueError, match="distance_threshold: expected a value > 0"):
        ransac(pts, nrm, "plane", distance_threshold=0.0, angle_threshold=0.1)
    with pytest.raises(
        ValueError, match=r"angle_threshold: expected a value in \(0, pi\)"
    ):
        ransac(pts, nrm, "plane", distance_threshold=1e-3, angle_threshold=4.0)
    with pytest.raises(ValueError, match="points, normals: expected matching shapes"):
        ransac(pts, nrm[:10], "plane", **kw)
    with pytest.raises(
        ValueError, match="normals: expected non-zero vectors, 20 are zero"
    ):
        ransac(pts, np.zeros((20, 3)), "plane", **kw)
    with pytest.raises(ValueError, match=r"weights: expected shape \(20,\)"):
        ransac(pts, nrm, "plane", weights=np.ones(3), **kw)
    with pytest.raises(ValueError, match="points: expected finite values"):
        ransac(np.full((20, 3), np.nan), nrm, "plane", **kw)


def test_weights_exclude_points():
    # zero weight on the lower plane's points: the upper plane wins even
    # though it has fewer points
    rng = np.random.default_rng(0)
    low = np.column_stack([rng.uniform(-0.1, 0.1, (300, 2)), np.zeros(300)])
    high = np.column_stack([rng.uniform(-0.1, 0.1, (100, 2)), np.full(100, 0.05)])
    pts = np.vstack([low, high])
    nrm = np.tile([0, 0, 1.0], (400, 1))
    w = np.r_[np.zeros(300), np.ones(100)]
    res = ransac(
        pts,
        nrm,
        "plane",
        distance_threshold=1e-3,
        angle_threshold=0.1,
        weights=w,
        rng=0,
    )
    assert_allclose(res.model.offset, 0.05, atol=1e-9)


def test_same_seed_same_result_regardless_of_history(synth):
    case = synth.make_case("half_cylinder", 3000, seed=4, outlier_fraction=0.2)
    kw = {"distance_threshold": synth.DIST_T, "angle_threshold": synth.ANGLE_T}
    first = ransac(case.points, case.normals, "cylinder", rng=123, **kw)
    # unrelated work that consumes other random streams
    np.random.default_rng(9).normal(size=1000)
    ransac(case.points, case.normals, "sphere", rng=7, **kw)
    second = ransac(case.points, case.normals, "cylinder", rng=123, **kw)
    assert first.model == second.model  # bit-identical parameters
    assert np.array_equal(first.inliers, second.inliers)
    assert (first.n_trials, first.n_degenerate) == (
        second.n_trials,
        second.n_degenerate,
    )
    gen_a = ransac(
        case.points, case.normals, "cylinder", rng=np.random.default_rng(5), **kw
    )
    gen_b = ransac(
        case.points, case.normals, "cylinder", rng=np.random.default_rng(5), **kw
    )
    assert gen_a.model == gen_b.model


def test_large_input_uses_subset_but_classifies_all(synth):
    case = synth.make_case("plane_patch", 30000, seed=2, outlier_fraction=0.2)
    res = ransac(
        case.points,
        case.normals,
        "plane",
        distance_threshold=synth.DIST_T,
        angle_threshold=synth.ANGLE_T,
        rng=0,
    )
    assert res.inliers.shape == (30000,)
    assert np.mean(res.inliers[case.is_inlier]) > 0.995
    assert isinstance(res.model, Plane)
