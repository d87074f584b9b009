"""Model selection against the systematic floor (issue 12, item 2).

Bowed planes are planes "flat to X mm" with the curvature they rejected; a
drum seen along one line is a cylinder, not a sphere; genuinely curved
surfaces whose sagitta clearly exceeds the floor stay curved. Expected
values come from the generating functions (closed forms) and from a plain
least-squares regression written here, not from surfid.fit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from surfid.fit import extract_surfaces, fit_surface
from surfid.fit.select import (
    FLATNESS_RELATIVE,
    curvature_beyond_floor,
    sagitta,
    systematic_floor,
)

KW = {"distance_threshold": 1.2e-3, "angle_threshold": math.radians(12.0)}


def _bowed_plane(synth, seed, bow=7e-3, length=1.0, width=0.6, n=4000):
    """z = bow (1 - (2u / length)^2): a 1 m x 0.6 m board bowed along u by ``bow``
    (a parabola: radius of curvature length^2 / (8 bow) at its crest)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-length / 2, length / 2, n)
    v = rng.uniform(-width / 2, width / 2, n)
    z = bow * (1.0 - (2.0 * u / length) ** 2)
    slope = -8.0 * bow * u / length**2
    nrm = np.column_stack([-slope, np.zeros(n), np.ones(n)])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    pts = np.column_stack([u, v, z]) + rng.normal(0.0, synth.SIGMA_D, (n, 3))
    return pts, synth.rotate_normals(nrm, synth.SIGMA_N, rng)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_plane_bowed_7mm_over_1m_is_a_plane_with_its_flatness(synth, seed):
    bow, length = 7e-3, 1.0
    pts, nrm = _bowed_plane(synth, seed, bow, length)
    fit = fit_surface(pts, nrm, rng=seed, **KW)
    assert fit.kind == "plane"
    assert fit.n_inliers == pts.shape[0]  # the bow stays in the plane
    flat = fit.flatness
    # residuals from a least-squares plane z = a + b u + c v of the observed
    # points (ordinary regression here; the slopes are < 0.03, so vertical and
    # orthogonal residuals agree to 0.05 %)
    design = np.column_stack([np.ones(len(pts)), pts[:, 0], pts[:, 1]])
    coef, *_ = np.linalg.lstsq(design, pts[:, 2], rcond=None)
    res = pts[:, 2] - design @ coef
    assert flat.peak_to_valley == pytest.approx(np.ptp(res), abs=0.1e-3)
    assert flat.rms == pytest.approx(np.sqrt(np.mean(res**2)), rel=0.01)
    # closed form for u uniform: the parabola's deviations from their mean have
    # RMS bow * sqrt(4/45) and span bow; the noise adds in quadrature / at the ends
    assert flat.rms == pytest.approx(math.hypot(bow * math.sqrt(4 / 45), synth.SIGMA_D),
                                     rel=0.03)
    assert bow < flat.peak_to_valley < bow + 8 * synth.SIGMA_D
    # the curvature it rejected: a cylinder of radius length^2 / (8 bow) = 17.9 m,
    # sagitta = the bow, weighed against 1 % of the 1 m chord
    assert flat.rejected_kind == "cylinder"
    assert flat.rejected_radius == pytest.approx(length**2 / (8 * bow), rel=0.03)
    assert flat.rejected_sagitta == pytest.approx(bow, rel=0.05)
    assert flat.floor == pytest.approx(FLATNESS_RELATIVE * length, rel=0.03)


def test_the_floor_decides_a_stated_accuracy_of_1mm_keeps_the_bow(synth):
    pts, nrm = _bowed_plane(synth, 0)
    # with a measuring system accurate to 1 mm the 7 mm bow is real curvature
    fit = fit_surface(pts, nrm, rng=0, flatness_tolerance=1e-3, **KW)
    assert fit.kind == "cylinder"
    assert fit.model.radius == pytest.approx(1.0 / (8 * 7e-3), rel=0.03)
    # and without any floor too (statistics alone: what surfid did before)
    assert fit_surface(pts, nrm, rng=0, flatness_tolerance=0.0, **KW).kind == "cylinder"
    # max_radius: no cylinder of 17.9 m accepted
    capped = fit_surface(pts, nrm, rng=0, flatness_tolerance=1e-3, max_radius=10.0, **KW)
    assert capped.kind == "plane"
    assert capped.flatness.rejected_radius == pytest.approx(17.86, rel=0.03)


def test_a_bow_twice_the_floor_is_curved(synth):
    # 20 mm over 1 m: twice the 1 % floor, a cylinder of 6.25 m
    pts, nrm = _bowed_plane(synth, 2, bow=20e-3)
    fit = fit_surface(pts, nrm, rng=2, **KW)
    assert fit.kind == "cylinder"
    # a parabola is not a circle: the best circle over the arc is a little tighter
    assert fit.model.radius == pytest.approx(1.0 / (8 * 20e-3), rel=0.05)
    s, chord = sagitta(fit)
    assert s == pytest.approx(20e-3, rel=0.06)
    assert chord == pytest.approx(1.0, rel=0.02)


ARC_40 = math.radians(40)
HALF_80 = math.radians(80)


def _barrel_band(synth, seed, radius=0.4, barrel=5.0, arc=ARC_40, width=5e-3,
                 n=1000):
    """A drum (radius 0.4 m, axis z) slightly barrelled (r = R - z^2 / (2 barrel)),
    probed along one band round it, 40° of arc and 5 mm wide."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(-arc / 2, arc / 2, n)
    z = rng.uniform(-width / 2, width / 2, n)
    r = radius - z**2 / (2 * barrel)
    nrm = np.column_stack([np.cos(th), np.sin(th), z / barrel])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    pts = np.column_stack([r * np.cos(th), r * np.sin(th), z])
    pts = pts + rng.normal(0.0, synth.SIGMA_D, pts.shape)
    return pts, synth.rotate_normals(nrm, synth.SIGMA_N, rng)


@pytest.mark.parametrize("seed", [0, 1, 3, 4])
def test_a_drum_probed_along_one_band_is_a_cylinder_not_a_sphere(synth, seed):
    # both a sphere and a cylinder of 0.4 m fit a 5 mm band; the sphere has a
    # parameter less and wins the BIC, but its curvature along the axis, over
    # the 5 mm the band spans, is 5^2 / (8 * 400) = 0.008 mm: nothing observed
    pts, nrm = _barrel_band(synth, seed)
    fit = fit_surface(pts, nrm, rng=seed, **KW)
    assert fit.kind == "cylinder"
    assert fit.model.radius == pytest.approx(0.4, abs=2e-3)
    assert abs(fit.model.axis_direction[2]) > 0.99


def test_a_barrelled_drum_probed_over_a_patch_stays_a_cylinder(synth):
    # 40° x 300 mm of a drum barrelled by 2.25 mm over its length
    pts, nrm = _barrel_band(synth, 5, barrel=5.0, width=0.3, n=3000)
    fit = fit_surface(pts, nrm, rng=5, **KW)
    assert fit.kind == "cylinder"
    assert fit.model.radius == pytest.approx(0.4, abs=3e-3)


def _cylinder_patch(synth, rng, radius, chord, length, n):
    half = math.asin(chord / (2 * radius))
    th = rng.uniform(-half, half, n)
    nrm = np.column_stack([np.sin(th), np.zeros(n), np.cos(th)])
    pts = radius * nrm + np.column_stack([np.zeros(n), rng.uniform(0, length, n), np.zeros(n)])
    pts = pts + rng.normal(0.0, synth.SIGMA_D, pts.shape)
    return pts, synth.rotate_normals(nrm, synth.SIGMA_N, rng)


def _cap(synth, rng, radius, diameter, n, sigma_n=None):
    a = math.asin(diameter / (2 * radius))
    c = rng.uniform(math.cos(a), 1.0, n)
    ph = rng.uniform(0, 2 * np.pi, n)
    s = np.sqrt(1 - c * c)
    nrm = np.column_stack([s * np.cos(ph), s * np.sin(ph), c])
    pts = radius * nrm + rng.normal(0.0, synth.SIGMA_D, (n, 3))
    return pts, synth.rotate_normals(nrm, synth.SIGMA_N if sigma_n is None else sigma_n, rng)


@pytest.mark.parametrize(
    ("name", "kind", "radius", "sag", "floor"),
    [
        # cylinder R 2 m over a 300 mm chord: sagitta 5.6 mm, floor 3 mm
        ("cylinder_2m", "cylinder", 2.0, 2.0 - math.sqrt(4 - 0.15**2), 3e-3),
        # cylinder R 5 m over 500 mm: 6.25 mm against 5 mm
        ("cylinder_5m", "cylinder", 5.0, 5.0 - math.sqrt(25 - 0.25**2), 5e-3),
        # sphere R 1.5 m, a 200 mm cap: 3.3 mm against 2 mm
        ("sphere_1.5m", "sphere", 1.5, 1.5 - math.sqrt(1.5**2 - 0.1**2), 2e-3),
        # a 40 mm cap of a 250 mm sphere (issue 12's small cap): 0.8 mm against 0.4 mm
        ("cap_40mm", "sphere", 0.25, 0.25 - math.sqrt(0.25**2 - 0.02**2), 0.4e-3),
        # 15° of a 150 mm post: chord 39 mm, sagitta 1.3 mm against 0.39 mm
        ("post_15deg", "cylinder", 0.15, 0.15 * (1 - math.cos(math.radians(7.5))),
         0.0039),
    ],
)
def test_curved_surfaces_above_the_floor_stay_curved(synth, name, kind, radius, sag, floor):
    del floor  # documents the case; the floor is computed from the fit's own chord
    rng = np.random.default_rng(7)
    if name == "cylinder_2m":
        pts, nrm = _cylinder_patch(synth, rng, 2.0, 0.3, 0.3, 3000)
    elif name == "cylinder_5m":
        pts, nrm = _cylinder_patch(synth, rng, 5.0, 0.5, 0.3, 3000)
    elif name == "post_15deg":
        pts, nrm = _cylinder_patch(synth, rng, 0.15, 2 * 0.15 * math.sin(math.radians(7.5)),
                                   0.1, 2000)
    elif name == "sphere_1.5m":
        pts, nrm = _cap(synth, rng, 1.5, 0.2, 3000)
    else:
        pts, nrm = _cap(synth, rng, 0.25, 0.04, 2000)
    fit = fit_surface(pts, nrm, rng=1, **KW)
    assert fit.kind == kind
    assert fit.model.radius == pytest.approx(radius, rel=0.03)
    s, chord = sagitta(fit)
    assert s == pytest.approx(sag, rel=0.1)
    assert s > systematic_floor(chord)


def test_robot_floor_keeps_the_simulator_scenes_curved(synth):
    # the cell's floor (1 mm, 1 %): a 400 mm drum over a 300 mm chord
    # (sagitta 29 mm) and a 600 mm sphere over a 300 mm patch (19 mm)
    rng = np.random.default_rng(8)
    drum = _cylinder_patch(synth, rng, 0.4, 0.3, 0.2, 2000)
    ball = _cap(synth, rng, 0.6, 0.3, 2000)
    for (pts, nrm), kind in ((drum, "cylinder"), (ball, "sphere")):
        fit = fit_surface(pts, nrm, rng=0, flatness_tolerance=1e-3, flatness_relative=0.01,
                          **KW)
        assert fit.kind == kind


def test_a_flat_board_reports_its_flatness_and_no_rejection_without_curved_fits(synth):
    rng = np.random.default_rng(9)
    n = 2000
    pts = np.column_stack([rng.uniform(-0.15, 0.15, (n, 2)), rng.normal(0, synth.SIGMA_D, n)])
    nrm = synth.rotate_normals(np.tile([0.0, 0.0, 1.0], (n, 1)), synth.SIGMA_N, rng)
    fit = fit_surface(pts, nrm, ["plane"], rng=0, **KW)
    assert fit.flatness.rejected_kind is None
    assert math.isnan(fit.flatness.rejected_radius)
    # RMS of the noise along z: sigma_d
    assert fit.flatness.rms == pytest.approx(synth.SIGMA_D, rel=0.05)
    design = np.column_stack([np.ones(n), pts[:, 0], pts[:, 1]])
    coef, *_ = np.linalg.lstsq(design, pts[:, 2], rcond=None)
    assert fit.flatness.peak_to_valley == pytest.approx(np.ptp(pts[:, 2] - design @ coef),
                                                        abs=0.02e-3)
    assert fit.flatness.to_dict()["rejected_radius_m"] is None


def test_floor_rules():
    assert systematic_floor(2.0) == pytest.approx(0.02)
    assert systematic_floor(2.0, 1e-3) == pytest.approx(1e-3)
    # a tolerance stated alone is the floor whatever the chord (the lead's
    # decision in issue 12 item 2: it was min(1 mm, 1 % of 50 mm) = 0.5 mm,
    # so a stated tolerance could only lower the floor); the relative term
    # applies when it is stated too, as a robot file's [accuracy] does
    assert systematic_floor(0.05, 1e-3) == pytest.approx(1e-3)
    assert systematic_floor(0.6, 20e-3) == pytest.approx(20e-3)
    assert systematic_floor(0.05, 1e-3, 0.01) == pytest.approx(0.5e-3)
    assert systematic_floor(2.0, 1e-3, 0.01) == pytest.approx(1e-3)
    assert systematic_floor(0.05, None, 0.02) == pytest.approx(1e-3)
    assert systematic_floor(2.0, 0.0) == 0.0
    assert systematic_floor(2.0, 0.0, 0.01) == 0.0
    # sagitta - floor > z * stderr(sagitta), stderr(sagitta) = sagitta stderr(R) / R
    assert curvature_beyond_floor(10e-3, 1.0, 0.01, 9e-3, 5.0)       # 1 mm > 5 * 0.1 mm
    assert not curvature_beyond_floor(10e-3, 1.0, 0.03, 9e-3, 5.0)   # 1 mm < 5 * 0.3 mm
    assert not curvature_beyond_floor(10e-3, 1.0, math.inf, 0.0, 5.0)
    # a zero floor is the test R > z stderr(R)
    assert curvature_beyond_floor(1e-3, 10.0, 1.9, 0.0, 5.0)
    assert not curvature_beyond_floor(1e-3, 10.0, 2.1, 0.0, 5.0)
    with pytest.raises(ValueError, match="flatness_tolerance: expected a value >= 0"):
        fit_surface(np.zeros((20, 3)), np.tile([0, 0, 1.0], (20, 1)), flatness_tolerance=-1.0,
                    **KW)
    with pytest.raises(ValueError, match="max_radius: expected a value > 0"):
        fit_surface(np.zeros((20, 3)), np.tile([0, 0, 1.0], (20, 1)), max_radius=0.0, **KW)


def test_probing_reselection_weighs_curvature_against_the_floor(synth):
    """reselect_models: a cylinder that wins the score on a board bowed 2 mm over
    300 mm (3 mm floor: 1 % of the chord, below the 5 mm stated accuracy) is a plane."""
    from surfid.fit import fit_cylinder
    from surfid.fit.probing import reselect_models

    pts, nrm = _bowed_plane(synth, 4, bow=2e-3, length=0.3, width=0.3, n=3000)
    m = pts.shape[0]
    kw = {"distance_threshold": 4e-3, "angle_threshold": math.radians(25)}
    cyl = fit_cylinder(pts, nrm, rng=0, **kw)
    assert cyl.model.radius == pytest.approx(0.3**2 / (8 * 2e-3), rel=0.1)
    notes: list = []
    [out] = reselect_models([cyl], pts, nrm, np.ones(m), np.arange(m) * 0.01,
                            np.zeros(m, int), kinds=["plane", "cylinder", "sphere"],
                            min_inliers=50, flatness_tolerance=5e-3, flatness_relative=0.01,
                            seed=0, notes=notes, **kw)
    assert out.kind == "plane"
    assert out.n_inliers == m
    assert out.flatness.rejected_kind == "cylinder"
    assert out.flatness.floor == pytest.approx(3e-3, rel=0.05)
    assert out.flatness.rejected_sagitta == pytest.approx(2e-3, rel=0.1)
    [note] = notes
    assert "does not clearly exceed the systematic floor 3.0" in note.message
    assert "a plane, flat to" in note.message
    # a stated accuracy of 0.5 mm: the 2 mm bow is real, the cylinder stays
    [kept] = reselect_models([cyl], pts, nrm, np.ones(m), np.arange(m) * 0.01,
                             np.zeros(m, int), kinds=["plane", "cylinder", "sphere"],
                             min_inliers=50, flatness_tolerance=0.5e-3, flatness_relative=0.01,
                             seed=0, **kw)
    assert kept.kind == "cylinder"


def test_extraction_keeps_a_bowed_plane_whole(synth):
    # the 7 mm bow is 6 times the 1.2 mm distance threshold: the plane that
    # replaced the cylinder keeps every point, also after the extraction's refit
    pts, nrm = _bowed_plane(synth, 0)
    notes: list = []
    fits = extract_surfaces(pts, nrm, rng=0, notes=notes, **KW)
    assert [(f.kind, f.n_inliers) for f in fits] == [("plane", pts.shape[0])]
    assert fits[0].flatness.rejected_kind == "cylinder"
    assert notes == []


def test_a_stated_tolerance_is_the_floor_even_above_one_percent(synth):
    """Issue 12 item 2 (the lead's decision): ``flatness_tolerance`` given alone
    is the floor in absolute terms, so it can also raise the floor above 1 %
    of the chord. A 0.6 m board bowed 13 mm (the box faces of pyRANSAC-3D's
    scan): a cylinder against the default floor (1 % of 0.6 m = 6 mm), a
    plane against a stated 20 mm, and a cylinder again when the caller also
    states 1 % (floor min(20 mm, 6 mm))."""
    bow, length = 13e-3, 0.6
    pts, nrm = _bowed_plane(synth, 5, bow=bow, length=length, width=0.4, n=3000)
    assert fit_surface(pts, nrm, rng=0, **KW).kind == "cylinder"
    fit = fit_surface(pts, nrm, rng=0, flatness_tolerance=20e-3, **KW)
    assert fit.kind == "plane"
    assert fit.n_inliers == pts.shape[0]
    assert fit.flatness.floor == pytest.approx(20e-3, rel=1e-9)
    assert fit.flatness.rejected_kind == "cylinder"
    assert fit.flatness.rejected_sagitta == pytest.approx(bow, rel=0.1)
    both = fit_surface(pts, nrm, rng=0, flatness_tolerance=20e-3, flatness_relative=0.01,
                       **KW)
    assert both.kind == "cylinder"
    # the parabola's radius of curvature at its crest, length^2 / (8 bow)
    assert both.model.radius == pytest.approx(length**2 / (8 * bow), rel=0.05)


def test_options_floor_from_the_robot_or_the_caller(robot):
    """FitOptions.with_floor_from: both terms from [accuracy] when the caller
    states neither; a caller's tolerance alone is absolute (no relative term);
    a caller's relative term alone is combined with the robot's tolerance."""
    from surfid.pipeline import FitOptions

    acc = robot.accuracy
    d = FitOptions().with_floor_from(robot)
    assert d.flatness_tolerance == acc.flatness
    assert d.flatness_relative == acc.flatness_relative
    t = FitOptions(flatness_tolerance=20e-3).with_floor_from(robot)
    assert (t.flatness_tolerance, t.flatness_relative) == (20e-3, None)
    assert systematic_floor(0.6, t.flatness_tolerance, t.flatness_relative) == 20e-3
    r = FitOptions(flatness_relative=0.02).with_floor_from(robot)
    assert (r.flatness_tolerance, r.flatness_relative) == (acc.flatness, 0.02)
    b = FitOptions(flatness_tolerance=5e-3, flatness_relative=0.01).with_floor_from(robot)
    assert (b.flatness_tolerance, b.flatness_relative) == (5e-3, 0.01)


def _exact_cylinder(radius=1.0, half_angle=HALF_80, length=1.0, n=800, seed=0):
    """Noise-free points and normals on a cylinder about z (no noise at all)."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(-half_angle, half_angle, n)
    nrm = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
    pts = radius * nrm + np.column_stack([np.zeros((n, 2)), rng.uniform(0, length, n)])
    return pts, nrm


def test_noise_free_curved_surfaces_stay_curved():
    """A surface whose sagitta exceeds the floor by orders of magnitude is curved
    however small the noise: exact data once had a negative residual sum of
    the normals (2 - 2 cos rounded below zero), an undetermined covariance
    (stderr inf) and came out a plane. Expected values: the generating
    radius; the sagitta R (1 - cos 80°) = 0.83 m against a 1 % floor of
    2 R sin 80° = 20 mm."""
    from surfid.fit import fit_cylinder, fit_sphere

    pts, nrm = _exact_cylinder()
    cyl = fit_cylinder(pts, nrm, rng=0, **KW)
    assert math.isfinite(cyl.stderr["radius"]) and cyl.stderr["radius"] < 1e-9
    fit = fit_surface(pts, nrm, rng=0, **KW)
    assert fit.kind == "cylinder"
    assert fit.model.radius == pytest.approx(1.0, abs=1e-9)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(800, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, 2] = np.abs(d[:, 2])  # a hemisphere of 0.5 m about (1, 2, 3)
    sph = fit_sphere(np.array([1.0, 2.0, 3.0]) + 0.5 * d, d, rng=0, **KW)
    assert math.isfinite(sph.stderr["radius"]) and sph.stderr["radius"] < 1e-9
    fit = fit_surface(np.array([1.0, 2.0, 3.0]) + 0.5 * d, d, rng=0, **KW)
    assert fit.kind == "sphere"
    assert fit.model.radius == pytest.approx(0.5, abs=1e-9)


def test_a_plane_far_beyond_the_floor_it_claims_is_refused(synth):
    """Whatever the curvature test says (here forced: the cylinder's radius
    stderr set to inf, "undetermined"), a plane is not accepted whose inliers
    span far more than the floor: a plane through a noise-free cylinder of
    1 m over +-80° would be 0.83 m from peak to valley against a 20 mm floor.
    The cylinder is kept."""
    import dataclasses

    from surfid.fit import fit_cylinder, fit_plane
    from surfid.fit.select import select_model

    pts, nrm = _exact_cylinder()
    cyl = fit_cylinder(pts, nrm, rng=0, **KW)
    blind = dataclasses.replace(cyl, stderr={**cyl.stderr, "radius": math.inf})
    wide = {"distance_threshold": 1.2e-3, "angle_threshold": math.radians(80)}
    cands = [blind]
    try:
        cands.append(fit_plane(pts, nrm, rng=0, **wide))
    except Exception:
        pass
    best, _ = select_model(cands, pts, nrm, kinds=["plane", "cylinder"], **KW)
    assert best.kind == "cylinder"
    # a genuinely bowed plane is still flattened with an undetermined stderr
    # (7 mm bow over 1 m against its 10 mm floor: the plane spans 7 mm + noise)
    pts, nrm = _bowed_plane(synth, 0)
    bowed = fit_cylinder(pts, nrm, rng=0, **KW)
    blind = dataclasses.replace(bowed, stderr={**bowed.stderr, "radius": math.inf})
    best, _ = select_model([blind], pts, nrm, kinds=["plane", "cylinder"], **KW)
    assert best.kind == "plane"
    assert best.n_inliers == pts.shape[0]


def test_probing_reselection_refuses_a_plane_far_beyond_its_floor():
    """reselect_models, as select_model: a cylinder whose radius stderr is
    undetermined (forced to inf) fails the curvature test, but the plane that
    would replace it spans 0.83 m (R (1 - cos 80°)) against a 20 mm floor;
    the cylinder stands."""
    import dataclasses

    from surfid.fit import fit_cylinder
    from surfid.fit.probing import reselect_models

    pts, nrm = _exact_cylinder()
    m = pts.shape[0]
    kw = {"distance_threshold": 4e-3, "angle_threshold": math.radians(25)}
    cyl = fit_cylinder(pts, nrm, rng=0, **kw)
    blind = dataclasses.replace(cyl, stderr={**cyl.stderr, "radius": math.inf})
    [out] = reselect_models([blind], pts, nrm, np.ones(m), np.arange(m) * 0.01,
                            np.zeros(m, int), kinds=["plane", "cylinder", "sphere"],
                            min_inliers=50, flatness_tolerance=20e-3, seed=0, **kw)
    assert out.kind == "cylinder"
    assert out.model.radius == pytest.approx(1.0, abs=1e-6)
