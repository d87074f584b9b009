"""Small surfaces in large clouds (RANSAC's scored subset) and the notes of
every early stop of the extraction (issue 12, item 1)."""

from __future__ import annotations

import numpy as np
import pytest

from surfid.errors import FitError
from surfid.fit import extract_surfaces, fit_cylinder, fit_plane, ransac
from surfid.fit.select import ExtractionNote


def _scatter(rng, k, lo=-0.5, hi=0.5):
    """k uniform outliers in a box, with uniformly random normals."""
    pts = rng.uniform(lo, hi, (k, 3))
    nrm = rng.normal(size=(k, 3))
    return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def _small_plane_in_clutter(synth, seed, n_plane=3000, n_total=20000):
    """A 300 x 300 mm plane z = 0.1 holding n_plane of n_total points."""
    rng = np.random.default_rng(seed)
    plane = np.column_stack([rng.uniform(-0.15, 0.15, (n_plane, 2)), np.full(n_plane, 0.1)])
    plane = plane + rng.normal(0.0, synth.SIGMA_D, plane.shape)
    up = synth.rotate_normals(np.tile([0.0, 0.0, 1.0], (n_plane, 1)), synth.SIGMA_N, rng)
    junk, junk_n = _scatter(rng, n_total - n_plane)
    return np.vstack([plane, junk]), np.vstack([up, junk_n]), n_plane


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_plane_of_15_percent_is_found_with_min_inliers_1000(synth, seed):
    # 3000 of 20 000 points: about 614 of the 4096 scored ones, which is below
    # min_inliers = 1000 although the plane has three times that many points
    pts, nrm, n_plane = _small_plane_in_clutter(synth, seed)
    fit = fit_plane(pts, nrm, distance_threshold=synth.DIST_T, angle_threshold=synth.ANGLE_T,
                    rng=seed, min_inliers=1000)
    assert abs(fit.model.normal[2]) > 0.9999
    assert fit.model.offset * np.sign(fit.model.normal[2]) == pytest.approx(0.1, abs=1e-4)
    # the plane's own points (the clutter lands within the thresholds rarely)
    assert n_plane * 0.99 <= fit.n_inliers <= n_plane * 1.02
    res = ransac(pts, nrm, "plane", distance_threshold=synth.DIST_T,
                 angle_threshold=synth.ANGLE_T, rng=seed, min_inliers=1000)
    assert res.inliers.shape == (pts.shape[0],)  # counted on all points
    assert res.n_inliers >= 0.99 * n_plane
    assert res.confidence >= 0.999


def test_too_small_a_plane_is_rejected_on_its_full_count(synth):
    pts, nrm, _n_plane = _small_plane_in_clutter(synth, 3)
    with pytest.raises(FitError, match=r"plane RANSAC: best model has .*need at least 3500"):
        fit_plane(pts, nrm, distance_threshold=synth.DIST_T, angle_threshold=synth.ANGLE_T,
                  rng=0, min_inliers=3500)


def test_scaled_count_confirms_a_surface_just_above_min_inliers(synth):
    # min_inliers just below the plane's size: the subset's scaled count falls
    # short about half the time by sampling noise alone; the margin and the
    # count on all points must accept it every time
    for seed in range(6):
        pts, nrm, n_plane = _small_plane_in_clutter(synth, 10 + seed)
        res = ransac(pts, nrm, "plane", distance_threshold=synth.DIST_T,
                     angle_threshold=synth.ANGLE_T, rng=seed, min_inliers=n_plane - 20)
        assert res.n_inliers >= n_plane - 20


def test_a_one_percent_cylinder_says_how_many_trials_it_needs(synth):
    rng = np.random.default_rng(4)
    m = 400
    t = rng.uniform(0.0, np.pi, m)
    ring = np.column_stack([np.cos(t), np.sin(t), np.zeros(m)])
    cyl = 0.05 * ring + np.column_stack([np.zeros((m, 2)), rng.uniform(0, 0.1, m)])
    junk, junk_n = _scatter(rng, 39600)
    pts, nrm = np.vstack([cyl, junk]), np.vstack([ring, junk_n])
    # two-point samples both on a 1 % surface: 1e-4 per trial; 2000 trials
    # sample one with probability 0.11 only (independent: 1 - (1 - (300/40000)^2)^2000)
    p = 1.0 - (1.0 - (300 / 40000) ** 2) ** 2000
    with pytest.raises(FitError, match=rf"probability {p:.2f} only: max_trials 2000 is below "
                                       r"the 1228\d\d trials needed for 0.999"):
        fit_cylinder(pts, nrm, distance_threshold=1e-3, angle_threshold=0.2, rng=0,
                     min_inliers=300)


# --------------------------------------------------------------------------
# extract_surfaces: every early stop is a note


def _two_planes(n=300):
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(0, 0.1, (n, 2)), np.zeros(n)])
    b = np.column_stack([np.full(n, 0.1), rng.uniform(0, 0.1, n), -rng.uniform(0, 0.1, n)])
    nrm = np.vstack([np.tile([0, 0, 1.0], (n, 1)), np.tile([1.0, 0, 0], (n, 1))])
    return np.vstack([a, b]), nrm


KW = {"distance_threshold": 1e-3, "angle_threshold": 0.2, "kinds": ["plane"], "rng": 0}


def test_no_note_when_every_point_is_assigned():
    pts, nrm = _two_planes()
    notes: list[ExtractionNote] = []
    fits = extract_surfaces(pts, nrm, notes=notes, **KW)
    assert [f.n_inliers for f in fits] == [300, 300]
    assert notes == []


def test_note_when_max_surfaces_is_reached():
    pts, nrm = _two_planes()
    notes: list[ExtractionNote] = []
    fits = extract_surfaces(pts, nrm, max_surfaces=1, notes=notes, **KW)
    assert len(fits) == 1
    [note] = notes
    assert (note.reason, note.n_unassigned, note.n_surfaces) == ("max_surfaces", 300, 1)
    assert "300 points unassigned: max_surfaces = 1 surfaces were found" in note.message


def test_note_when_too_few_points_are_left():
    pts, nrm = _two_planes()
    rng = np.random.default_rng(1)
    junk, junk_n = _scatter(rng, 20, 0.3, 0.5)
    notes: list[ExtractionNote] = []
    fits = extract_surfaces(np.vstack([pts, junk]), np.vstack([nrm, junk_n]), notes=notes, **KW)
    assert len(fits) == 2
    [note] = notes
    assert (note.reason, note.n_unassigned) == ("too_few_left", 20)
    assert "fewer than min_inliers = 50 points are left" in note.message


def test_note_when_nothing_can_be_fitted_names_each_kind():
    pts, nrm = _two_planes()
    rng = np.random.default_rng(2)
    junk, junk_n = _scatter(rng, 200, 0.3, 0.6)
    notes: list[ExtractionNote] = []
    fits = extract_surfaces(np.vstack([pts, junk]), np.vstack([nrm, junk_n]), notes=notes,
                            min_inliers=100, distance_threshold=1e-3, angle_threshold=0.2,
                            rng=0)
    assert len(fits) == 2
    [note] = notes
    assert (note.reason, note.n_unassigned) == ("nothing_fitted", 200)
    for kind in ("plane", "cylinder", "sphere"):
        assert f"{kind}: {kind} RANSAC" in note.message


def test_note_when_the_connected_part_is_too_small():
    # one plane made of 8 separate 60-point patches: the plane has 480 inliers,
    # each connected part 60 < min_inliers = 100
    rng = np.random.default_rng(3)
    centres = np.array([[i * 0.1, j * 0.1] for i in range(4) for j in range(2)])
    xy = np.vstack([c + rng.uniform(-0.005, 0.005, (60, 2)) for c in centres])
    pts = np.column_stack([xy, np.zeros(len(xy))])
    nrm = np.tile([0, 0, 1.0], (len(xy), 1))
    notes: list[ExtractionNote] = []
    fits = extract_surfaces(pts, nrm, min_inliers=100, connectivity_radius=0.01, notes=notes,
                            **KW)
    assert fits == []
    [note] = notes
    assert (note.reason, note.n_unassigned, note.n_surfaces) == ("part_too_small", 480, 0)
    assert "largest spatially connected part has only 60" in note.message
    assert "60, 60, 60, 60, 60, ..." in note.message


def test_note_when_the_refit_fails(monkeypatch):
    from surfid.fit import extract, surface

    pts, nrm = _two_planes()
    original = surface.refine_arrays
    calls = {"n": 0}

    def fourth_fails(*args, **kwargs):
        # per round: the fit of the plane kind (surface), then the refit of its
        # connected part (extract); the 4th call is the second round's refit
        calls["n"] += 1
        if calls["n"] == 4:
            raise FitError("plane refinement: 3 inliers of 300, need at least 6")
        return original(*args, **kwargs)

    monkeypatch.setattr(surface, "refine_arrays", fourth_fails)
    monkeypatch.setattr(extract, "refine_arrays", fourth_fails)
    notes: list[ExtractionNote] = []
    fits = extract_surfaces(pts, nrm, notes=notes, **KW)
    assert len(fits) == 1
    [note] = notes
    assert (note.reason, note.n_unassigned, note.n_surfaces) == ("refine_failed", 300, 1)
    assert "refitting the plane on its 300 connected points failed (plane refinement: " in (
        note.message)


def test_pipeline_reports_the_extraction_stop(robot):
    from surfid.pipeline import FitOptions, _Collector, analyse_logs
    from tests.report.synth import synthetic_log

    log, _ = synthetic_log(robot, "plane", duration=6.0)
    col = _Collector()
    data, contact, _ = analyse_logs([log], robot, kinds=["plane"], collector=col,
                                    options=FitOptions(min_inliers=10**6))
    assert data.fits == ()
    msgs = [n["message"] for n in col.notes if n["step"] == "fit"]
    n_points = contact["n_points"]
    assert any(f"surface extraction stopped after 0 surfaces with {n_points} points "
               "unassigned: fewer than min_inliers = 1000000 points are left" in m for m in msgs)
