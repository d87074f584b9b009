"""Reproducibility: the same seed gives bit-identical results whatever the
call history and the number of BLAS/OpenMP threads."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np

from surfid.fit import extract_surfaces, fit_surface

SCRIPT = textwrap.dedent(
    """
    import hashlib, json, numpy as np
    from surfid.fit import fit_surface, perturb_normals
    rng = np.random.default_rng(0)
    t = rng.uniform(0, np.pi, 30000); z = rng.uniform(-0.1, 0.1, 30000)
    nrm = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)])
    pts = 0.1 * nrm + np.c_[np.zeros((30000, 2)), z] + rng.normal(0, 3e-4, (30000, 3))
    nrm = perturb_normals(nrm, np.radians(3), rng)
    pts[:6000] = rng.uniform(pts.min(0), pts.max(0), (6000, 3))
    fit = fit_surface(pts, nrm, distance_threshold=1.2e-3,
                      angle_threshold=np.radians(12), rng=42)
    out = {"model": {k: v for k, v in fit.model.to_dict().items()},
           "cov": [float(v).hex() for v in np.ravel(fit.covariance)],
           "inliers": hashlib.sha256(fit.inliers.tobytes()).hexdigest()}
    out["model"] = {k: ([float(x).hex() for x in v] if isinstance(v, list)
                        else (float(v).hex() if not isinstance(v, str) else v))
                    for k, v in out["model"].items()}
    print(json.dumps(out, sort_keys=True))
    """
)


def _run(threads: str) -> str:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = threads
    res = subprocess.run(
        [sys.executable, "-c", SCRIPT],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    )
    return res.stdout.strip()


def test_thread_count_does_not_change_results():
    assert _run("1") == _run("2")


def test_call_history_does_not_change_results(synth):
    case = synth.make_case("thesis_strip", 2000, seed=3, outlier_fraction=0.2)
    kw = {"distance_threshold": synth.DIST_T, "angle_threshold": synth.ANGLE_T}
    a = fit_surface(case.points, case.normals, rng=17, **kw)
    for seed in range(3):  # other fits in between, other streams
        fit_surface(case.points[::2], case.normals[::2], rng=seed, **kw)
        np.random.default_rng(seed).random(100)
    b = fit_surface(case.points, case.normals, rng=17, **kw)
    assert a.model == b.model
    assert np.array_equal(a.inliers, b.inliers)
    assert np.array_equal(a.covariance, b.covariance)
    assert a.bic == b.bic


def test_extraction_reproducible(synth):
    case = synth.make_case("plane_patch", 1500, seed=1, outlier_fraction=0.1)
    kw = {"distance_threshold": synth.DIST_T, "angle_threshold": synth.ANGLE_T}
    first = extract_surfaces(case.points, case.normals, rng=5, **kw)
    fit_surface(case.points, case.normals, rng=1, **kw)
    second = extract_surfaces(case.points, case.normals, rng=5, **kw)
    assert [f.model for f in first] == [f.model for f in second]
    assert all(
        np.array_equal(f.inliers, g.inliers) for f, g in zip(first, second, strict=True)
    )
