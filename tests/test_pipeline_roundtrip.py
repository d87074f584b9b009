"""Fixes found with benchmarks/bench_roundtrip.py, checked against the simulator's truth.

- free air for the bias drift: a raster lift shorter than the spring compression
  leaves the pen resting on the surface; those samples are not free air;
- the sensor-offset uncertainty in the reported covariance (offset and normals);
- extraction keeps every raster line of one surface;
- end to end: the thesis-plane raster gives one plane, no spurious one, errors
  within the reported standard errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from surfid.contact import SegmentParams
from surfid.contact.points import ContactPoints
from surfid.fit import extract_surfaces
from surfid.fit.probing import add_offset_covariance
from surfid.io.records import ProbeLog
from surfid.pipeline import FitOptions, identify
from surfid.wrench.free_air import free_air_samples
from surfid.wrench.offset_error import BIAS_DRIFT_RATE, offset_sigma

LIMITS = {"distance_threshold": FitOptions().distance_threshold,
          "angle_threshold": FitOptions().angle_threshold}


def _points(x, n, rot, terms, use_force) -> ContactPoints:
    """Contact points pressed with 4 N along the base z axis."""
    m = x.shape[0]
    return ContactPoints(points=x, normals=n, weights=np.ones(m), time=np.zeros(m),
                         run=np.zeros(m, int), force=np.tile([0, 0, 4.0], (m, 1)),
                         rotations=rot, use_force=use_force, offset_terms=terms)


@pytest.fixture(scope="module")
def plane_raster(robot):
    """The thesis plane (45° to the tool) with two raster lines and a 10 mm lift."""
    from surfid.sim import load_scene, raster_trajectory, simulate_probing

    traj = raster_trajectory(robot, start_offset=(0.0, 0.0, -0.025), line_direction=(0, 0, 1),
                             step_direction=(1, 0, 0), line_length=0.05, n_lines=2,
                             spacing=0.04, speed=0.01, lift=0.01, settle=3.0)
    return simulate_probing(robot, load_scene("plane", robot), traj, rng=100)


def test_free_air_excludes_a_lift_shorter_than_the_compression(plane_raster, robot):
    res = plane_raster
    truth = res.truth
    # the 10 mm lift is shorter than the 11.4 mm compression at 4 N: the truth
    # has the pen touching through the whole raster, at below the exit force
    assert len(truth.intervals) == 1
    free = free_air_samples(robot, res.log, 4.0, SegmentParams())
    assert free.sum() > 1000
    assert not np.any(free & truth.in_contact)


def test_bias_sigma_grows_as_a_random_walk_away_from_the_knots():
    from surfid.wrench.bias import KNOT_NOISE_FACTOR, BiasDrift

    log = ProbeLog(t=np.arange(0, 50, 0.5), q=np.zeros((100, 6)), wrench=np.zeros((100, 6)))
    bias = BiasDrift(knot_times=np.array([10.0, 20.0]), knots=np.zeros((2, 6)),
                     stretches=((0.0, 21.0),), method="pchip", n_free=200, n_contact=0)
    noise = np.array([0.7, 0.7, 0.7])
    t = np.array([10.0, 15.0, 30.0])
    s = offset_sigma(log, (bias, noise), t)
    var_knot = (KNOT_NOISE_FACTOR * 0.7) ** 2 / 100  # 200 free samples, 2 knots
    q = BIAS_DRIFT_RATE**2  # two knots: no interior knot, the prior rate
    # at a knot; mid-way between two knots (Brownian bridge 5 * 5 / 10); 10 s beyond
    np.testing.assert_allclose(s[:, 0], np.sqrt(var_knot + q * np.array([0.0, 2.5, 10.0])))
    # without an estimate: the drift since the start of the run
    np.testing.assert_allclose(offset_sigma(log, None, t)[:, 2], np.sqrt(q * t))


def test_offset_uncertainty_enters_the_plane_offset(robot):
    # a plane z = 0 probed with tool-axis normals (z_S = -n): an offset error b on
    # Fz_S shifts every point by b / k along the normal, so the plane offset's
    # variance gains (sigma_z / k)^2; the lateral offsets do not move tool normals
    from surfid.fit import fit_plane

    rng = np.random.default_rng(0)
    m = 2000
    x = np.column_stack([rng.uniform(-0.05, 0.05, (m, 2)), rng.normal(0, 3e-4, m)])
    n = np.tile([0.0, 0.0, 1.0], (m, 1))
    fit = fit_plane(x, n, distance_threshold=4e-3, angle_threshold=0.4, rng=0)
    rot = np.tile(np.diag([1.0, -1.0, -1.0]), (m, 1, 1))  # z_S = -z
    terms = np.tile([0.1, 0.1, 0.2, 0.0], (m, 1))  # knot noise only, no drift age
    out = add_offset_covariance(fit, _points(x, n, rot, terms, np.zeros(m, bool)), robot=robot,
                                **LIMITS)
    k = robot.tool.spring_constant
    j = list(fit.param_names).index("offset")
    added = out.covariance[j, j] - fit.covariance[j, j]
    assert added == pytest.approx((0.2 / k) ** 2, rel=1e-3)
    tilt = [list(fit.param_names).index(p) for p in ("tilt_x", "tilt_y")]
    assert np.allclose(out.covariance[np.ix_(tilt, tilt)], fit.covariance[np.ix_(tilt, tilt)],
                       atol=1e-12)
    # with force normals, an offset b across the normal turns them by b / |F|
    out_f = add_offset_covariance(fit, _points(x, n, rot, terms, np.ones(m, bool)),
                                  robot=robot, **LIMITS)
    tilt_var = np.diag(out_f.covariance)[tilt] - np.diag(fit.covariance)[tilt]
    # the fit weighs normals and points; the tilt moves by at most b / |F| rad
    assert np.all(tilt_var > 0) and np.all(tilt_var <= (0.1 / 4.0) ** 2 * (1 + 1e-6))


def test_extraction_keeps_every_raster_line_of_a_plane():
    # two lines 40 mm apart, 0.05 mm between samples: the automatic connectivity
    # radius (from the spacing along the path) splits them, both are the plane
    rng = np.random.default_rng(1)
    s = np.arange(0, 0.05, 5e-5)
    a = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    b = a + np.array([0.0, 0.04, 0.0])
    pts = np.vstack([a, b]) + rng.normal(0, 3e-4, (2 * s.size, 3))
    nrm = np.tile([0.0, 0.0, 1.0], (2 * s.size, 1)) + rng.normal(0, 0.03, (2 * s.size, 3))
    fits = extract_surfaces(pts, nrm, distance_threshold=4e-3, angle_threshold=0.4,
                            kinds=["plane"], rng=0)
    assert len(fits) == 1
    assert fits[0].n_inliers == 2 * s.size


def test_thesis_plane_raster_end_to_end(plane_raster, robot, tmp_path):
    from surfid.io import write_log

    path = tmp_path / "plane.txt"
    write_log(plane_raster.log, path, robot, format="exc")
    plane_raster.write_truth(tmp_path / "plane.truth.json")
    rep = identify(path, robot=robot, nominal=tmp_path / "plane.truth.json")
    assert [f.kind for f in rep.fits] == ["plane"]  # no spurious transient plane
    true = plane_raster.truth.scene.surfaces[0].primitive
    fit = rep.fits[0]
    tilt = math.acos(min(1.0, abs(float(np.dot(fit.model.normal, true.normal)))))
    se = fit.grouped_stderr()
    assert tilt < math.radians(1.5)
    assert tilt < 4.0 * se["normal"]
    c = rep.data.points_base[np.asarray(fit.inliers, bool)].mean(axis=0)
    off = abs(float(c @ fit.model.normal - fit.model.offset)
              - float(c @ true.normal - true.offset) * np.sign(fit.model.normal @ true.normal))
    assert off < 1e-3 and off < 4.0 * se["offset"]


def test_line_width_tells_a_single_line_from_a_patch():
    from surfid.fit.probing import LINE_WIDTH, line_width

    s = np.linspace(0.0, 0.08, 800)
    line = np.column_stack([np.zeros_like(s), s, np.zeros_like(s)])
    assert line_width(line) < 1e-9
    # two lines 40 mm apart: half the points at +-20 mm, standard deviation 20 mm
    two = np.vstack([line, line + np.array([0.04, 0.0, 0.0])])
    assert line_width(two) == pytest.approx(4 * 0.02, rel=1e-6)
    assert line_width(two) > LINE_WIDTH
