"""Statistical acceptance on the seven cases of the issue (fast versions).

Reference values are the Cramér–Rao bounds (validated in test_fit_crlb.py
against closed forms and finite differences); errors are computed here, in
the local parameters of docs/fitting.md, independently of surfid.fit.local.

Sampling noise sets the bands: with S seeds the RMSE/CRLB of an efficient
estimator scatters by about 1/sqrt(2 S) (0.09 at S = 60), so this suite checks
<= 1.3; ``benchmarks/bench_fit.py`` runs the issue's 1.1 with 500 seeds.
"""

from __future__ import annotations

import numpy as np

from surfid.fit import (
    PARAM_GROUPS,
    PARAM_NAMES,
    crlb,
    fit_cylinder,
    fit_plane,
    fit_sphere,
    fit_surface,
)

FITTERS = {"plane": fit_plane, "cylinder": fit_cylinder, "sphere": fit_sphere}
N_POINTS = 2000


def _normalised_errors(synth, case, fit):
    bound = crlb(case.truth, case.clean, sigma_d=synth.SIGMA_D, sigma_n=synth.SIGMA_N)
    err = synth.local_errors(case.truth.kind, fit.model, case.truth, bound.frame)
    se = np.sqrt(np.diag(bound.covariance))
    names = PARAM_NAMES[case.truth.kind]
    grouped = []
    for members in PARAM_GROUPS[case.truth.kind].values():
        idx = [names.index(m) for m in members]
        grouped.append(np.sqrt(np.sum(err[idx] ** 2) / np.sum(se[idx] ** 2)))
    return err, err / se, np.array(grouped)


def test_outlier_free_accuracy_and_calibration(synth, case_name):
    z_crlb, z_fit = [], []
    for seed in range(60):
        case = synth.make_case(case_name, N_POINTS, seed=seed)
        fit = FITTERS[case.truth.kind](
            case.points,
            case.normals,
            distance_threshold=synth.DIST_T,
            angle_threshold=synth.ANGLE_T,
            rng=seed,
        )
        err, z, _ = _normalised_errors(synth, case, fit)
        # reported stderr are in the fit's own frame, which differs from the
        # truth frame by a tiny rotation; compare errors against them as is
        z_crlb.append(z)
        z_fit.append(err / np.array([fit.stderr[k] for k in fit.param_names]))
    rmse_ratio = np.sqrt(np.mean(np.square(z_crlb), axis=0))
    calibration = np.sqrt(np.mean(np.square(z_fit), axis=0))
    assert np.all(rmse_ratio <= 1.3), rmse_ratio
    assert np.all((calibration >= 0.75) & (calibration <= 1.3)), calibration


def test_robust_to_uniform_outliers(synth):
    worst_grouped, worst_param = [], []
    for name in synth.CASES:
        case_grouped = []
        for seed in range(20):
            case = synth.make_case(
                name, N_POINTS, seed=500 + seed, outlier_fraction=0.2
            )
            fit = fit_surface(
                case.points,
                case.normals,
                distance_threshold=synth.DIST_T,
                angle_threshold=synth.ANGLE_T,
                rng=seed,
            )
            assert fit.kind == case.truth.kind, (name, seed)
            recall = np.mean(fit.inliers[case.is_inlier])
            assert recall >= 0.995, (name, seed, recall)
            _, z, g = _normalised_errors(synth, case, fit)
            assert np.max(np.abs(z)) < 10.0, (name, seed, z)  # no gross failure
            case_grouped.append(g.max())
            worst_param.append(np.max(np.abs(z)))
        # per case, looser (20 seeds): an efficient estimator gives a median
        # of the worst group of about 1.0 to 1.3
        assert np.median(case_grouped) <= 1.5, (name, case_grouped)
        assert np.percentile(case_grouped, 90) <= 2.8, (name, case_grouped)
        worst_grouped.extend(case_grouped)
    # the figures, pooled over the 140 runs; the physical groups
    # (normal / axis angle, axis position, centre, offset, radius)
    assert np.median(worst_grouped) <= 1.3
    assert np.percentile(worst_grouped, 90) <= 2.5
    # per individual parameter the worst of 3-5 |z| has a median of 1.3-1.5
    # and a 90th percentile of 2.1-2.3 for an efficient estimator
    assert np.median(worst_param) <= 1.6
    assert np.percentile(worst_param, 90) <= 2.6


def test_robust_large_inputs(synth, case_name):
    for seed in range(2):
        case = synth.make_case(case_name, 20000, seed=900 + seed, outlier_fraction=0.2)
        fit = fit_surface(
            case.points,
            case.normals,
            distance_threshold=synth.DIST_T,
            angle_threshold=synth.ANGLE_T,
            rng=seed,
        )
        assert fit.kind == case.truth.kind
        assert np.mean(fit.inliers[case.is_inlier]) >= 0.995
        _, z, _ = _normalised_errors(synth, case, fit)
        assert np.max(np.abs(z)) < 5.0, z
