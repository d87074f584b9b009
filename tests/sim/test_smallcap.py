"""Small caps (issue 12, item 3): the force normals must carry their information.

A sphere of R = 250 mm probed by a 40 mm spiral (half-angle 9.2°) with the
simulator's default noise and drift: the points alone fix its radius to about
6 mm, the friction-free force normals bring the bound to about 4 mm
(``benchmarks/bench_smallcap.py``). Here one seeded session goes through the
pipeline's contact steps (:func:`surfid.pipeline.analyse_logs`) and the
normals it hands the fitter are compared with the simulator's true normals at
the same samples: on a small cap a degree of systematic normal error is
millimetres of radius.
"""

from __future__ import annotations

import numpy as np
import pytest

from surfid.pipeline import analyse_logs
from surfid.sim import load_scene, simulate_probing, spiral_trajectory


@pytest.fixture(scope="module")
def session(robot):
    scene = load_scene("smallcap_sphere", robot)
    res = simulate_probing(robot, scene, spiral_trajectory(robot, turns=2.0, radius=0.03),
                           rng=3)
    data, _, _ = analyse_logs([res.log], robot, kinds=["sphere"])
    idx = np.searchsorted(res.log.t, data.point_time)
    assert np.allclose(res.log.t[idx], data.point_time)
    return res, data, idx


def _angles(a, b):
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def test_small_cap_normals_are_force_normals_without_systematic_tilt(session):
    res, data, idx = session
    true_n = res.truth.normal[idx]
    ang = _angles(data.normals_base, true_n)
    w = data.weights
    # the force noise alone (0.7 N per sample, filtered at 5 Hz, over 4 N) turns the
    # normals by about 2.2° per tangent axis, a Rayleigh RMS of 3.1°; the tool axis
    # leans by the friction angle atan(0.1) = 5.7° and lags: the lift-off ramps fell
    # back to it (and the old friction removal added the velocity's lean)
    # measured on seeds 3, 4, 5: RMS 3.2, 2.9, 3.4° and 0.7, 0.2, 2 % beyond 7° here;
    # 4.8, 5.1, 4.6° and 13, 16, 12 % with the old friction removal and fallback
    rms = float(np.sqrt(np.average(ang**2, weights=w)))
    assert rms < 3.8
    assert float(np.average(ang > 7.0, weights=w)) < 0.05


def _bench():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_smallcap.py"
    spec = importlib.util.spec_from_file_location("bench_smallcap", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "seed", "lateral"), [
    ("sphere", 0, ("center_x", "center_y")),
    ("sphere", 1, ("center_x", "center_y")),
    ("cylinder", 0, ("shift_y",)),
])
def test_small_cap_stderr_follows_the_bound(robot, tmp_path, kind, seed, lateral):
    # the sensor offset's error is estimated with the surface (the contacts fix
    # the cap's apex laterally far better than the free-air knots fix the lateral
    # offset) and its remaining error is modelled as the smooth drift's posterior:
    # the lateral stderr is near the Cramér-Rao bound of points + normals with the
    # bias estimated (was 3 times it: the knots' error taken as one offset of the
    # whole run, not estimable from the contacts; seeds 0, 1: sphere centre 0.9 mm
    # against a bound of 0.3 mm, cylinder shift 1.5 mm against 0.45 mm), and every
    # error stays within its stderr
    from surfid.fit.local import local_parameters
    from surfid.io import write_log
    from surfid.pipeline import identify
    from surfid.sim import SensorNoise

    b = _bench()
    scene = load_scene(b.SCENES[kind], robot)
    true = scene.surfaces[0].primitive
    noise = SensorNoise()
    res = simulate_probing(robot, scene, spiral_trajectory(robot), rng=seed, noise=noise)
    path = tmp_path / f"{kind}.txt"
    write_log(res.log, path, robot, format="exc")
    rep = identify(path, robot=robot, kinds=[kind], seed=seed)
    fit = max((f for f in rep.fits if f.kind == kind), key=lambda f: f.n_inliers)
    frame = np.asarray(fit.frame)
    err = dict(zip(fit.param_names,
                   local_parameters(fit.model, frame) - local_parameters(true, frame),
                   strict=True))
    bound = b.session_bound(robot, res, true, frame, noise).stderr
    for name in fit.param_names:
        assert abs(err[name]) <= 3.5 * fit.stderr[name], name
    for name in lateral:
        assert fit.stderr[name] <= 1.8 * bound[name], (name, fit.stderr[name], bound[name])
    assert fit.stderr["radius"] <= 1.8 * bound["radius"]
