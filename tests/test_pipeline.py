"""The fit pipeline: end to end on the simulator, atomic outputs, warnings, merging."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from surfid.errors import FitError, PipelineError
from surfid.pipeline import FitOptions, analyse_logs, autocorrelation_time, identify, run_fit
from tests.report.synth import synthetic_log, write_synthetic

# The thesis cylinder (r = 400 mm, axis along base x) moved to 15 mm in front of
# the tool so that the search is short; the circle runs at twice the thesis speed.
NEAR_CYLINDER = """\
format_version = 1
name = "near_cylinder"
description = "Thesis cylinder, surface 15 mm in front of the tool at the start pose"

[frame]
origin = "start_tcp"
start_joints_deg = [0.0, 0.0, 0.0, 90.0, 90.0, 0.0]

[[surface]]
name = "drum"
kind = "cylinder"
axis_point_mm = [0.0, 415.0, 0.0]
axis_direction = [1.0, 0.0, 0.0]
radius_mm = 400.0

[surface.bounds]
center_mm = [-150.0, 415.0, 0.0]
length_mm = 1000.0
"""

# Accuracy targets for the simulated thesis cylinder (docs/fit.md): absolute, and
# within K_SIGMA reported standard errors.
TARGET_RADIUS_M = 0.010
TARGET_AXIS_SHIFT_M = 0.010
TARGET_TILT_RAD = math.radians(1.0)
TARGET_RMS_M = 1.0e-3
K_SIGMA = 4.0


@pytest.fixture(scope="module")
def simulated_cylinder(robot, tmp_path_factory):
    """A 45 s simulated session on the thesis cylinder: log, truth JSON and scene file."""
    from surfid.io import write_log
    from surfid.sim import circle_trajectory, load_scene, simulate_probing

    root = tmp_path_factory.mktemp("simcyl")
    scene_path = root / "near_cylinder.toml"
    scene_path.write_text(NEAR_CYLINDER, encoding="utf-8")
    res = simulate_probing(robot, load_scene(scene_path, robot),
                           circle_trajectory(robot, speed=2.0, wait_for_contact=True),
                           rng=1, duration=45.0)
    log_path = root / "cylinder.txt"
    write_log(res.log, log_path, robot, format="exc")
    truth_path = root / "cylinder.truth.json"
    res.write_truth(truth_path)
    return log_path, truth_path, scene_path


def test_end_to_end_simulated_cylinder(simulated_cylinder, tmp_path, runner):
    """simulate -> surfid fit --json -> the values match the truth within the targets."""
    from surfid.cli import main
    from surfid.fit.primitives import Cylinder

    log_path, truth_path, _ = simulated_cylinder
    out = tmp_path / "out"
    res = runner.invoke(main, ["fit", str(log_path), "-o", str(out), "--json",
                               "--nominal", str(truth_path)])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report == json.loads((out / "report.json").read_text(encoding="utf-8"))
    truth = json.loads(truth_path.read_text(encoding="utf-8"))
    drum = Cylinder.from_dict(truth["scene"]["surfaces"][0]["primitive"])
    cylinders = [s for s in report["surfaces"] if s["kind"] == "cylinder"]
    assert len(report["surfaces"]) == 1 and len(cylinders) == 1, [
        (s["kind"], s["n_inliers"]) for s in report["surfaces"]]
    s = cylinders[0]
    assert s["name"] == "drum"  # named after the nominal it matched
    se = s["stderr"]
    a = np.array(s["axis_direction"])
    tilt = math.acos(min(1.0, abs(float(a @ drum.axis_direction))))
    p = np.array(s["axis_point_m"])
    w = p - drum.axis_point
    shift = float(np.linalg.norm(w - (w @ drum.axis_direction) * drum.axis_direction))
    dr = s["radius_m"] - drum.radius
    assert abs(dr) < TARGET_RADIUS_M and abs(dr) < K_SIGMA * se["radius_m"]
    assert tilt < TARGET_TILT_RAD and tilt < K_SIGMA * se["axis_angle_rad"]
    assert shift < TARGET_AXIS_SHIFT_M and shift < K_SIGMA * se["axis_position_m"]
    assert s["rms_m"] < TARGET_RMS_M
    # the nominal comparison says the same
    nom = s["nominal"]
    assert nom["radius_diff_m"] == pytest.approx(dr, abs=1e-9)
    assert nom["tilt_rad"] == pytest.approx(tilt, abs=1e-9)
    # the contacts found are those of the truth (within the trimming)
    t_truth = [(iv["t_start"], iv["t_stop"]) for iv in truth["intervals"]]
    for t0, t1 in report["contact"]["segments"]:
        assert any(a0 - 0.05 <= t0 and t1 <= a1 + 0.05 for a0, a1 in t_truth)
    # every file announced is there, nothing else
    assert sorted(p.name for p in out.iterdir()) == sorted(report["outputs"])


def test_simulator_scene_file_works_as_nominal(simulated_cylinder, robot):
    log_path, _, scene_path = simulated_cylinder
    result = identify(log_path, robot=robot, kinds=["cylinder", "plane"], nominal=scene_path)
    [s] = result.surfaces
    assert s["name"] == "drum"
    assert s["nominal"]["tilt_rad"] < TARGET_TILT_RAD
    assert result.report["nominal"]["unmatched"] == []


def test_failure_leaves_nothing_in_outdir(robot, tmp_path, monkeypatch):
    import surfid.report.html as html

    log = tmp_path / "plane.txt"
    write_synthetic(log, robot, "plane", duration=6.0)

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(html, "write_html", boom)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="disk full"):
        run_fit(log, out, robot=robot, kinds=["plane"])
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plane.txt"]  # no temp folder left


def test_existing_outdir_needs_overwrite(robot, tmp_path):
    log = tmp_path / "plane.txt"
    write_synthetic(log, robot, "plane", duration=6.0)
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("old")
    with pytest.raises(PipelineError, match=r"out: exists and is not empty \(use --overwrite"):
        run_fit(log, out, robot=robot, kinds=["plane"])
    assert (out / "old.txt").exists()
    opts = FitOptions(write_html=False, write_mcap=False, write_mesh=False)
    result = run_fit(log, out, robot=robot, kinds=["plane"], overwrite=True, options=opts)
    assert not (out / "old.txt").exists()
    assert sorted(p.name for p in out.iterdir()) == sorted(result.report["outputs"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "plane.txt"]


def test_no_contact_is_a_fit_error(robot):
    log, _ = synthetic_log(robot, "plane", duration=4.0, force=0.5)
    with pytest.raises(FitError, match=r"no contact found in 400 samples \(largest filtered "
                                       r"normal force 0\.\d+ N; contact starts at 2 N\)"):
        analyse_logs([log], robot)


def test_bad_kinds(robot):
    log, _ = synthetic_log(robot, "plane", duration=4.0)
    with pytest.raises(PipelineError, match=r"kinds: expected a non-empty subset of plane, "
                                            r"cylinder, sphere, got torus"):
        analyse_logs([log], robot, kinds=["torus"])


def test_reader_notes_and_own_warnings_reach_the_report(robot):
    from dataclasses import replace

    from surfid.io.records import Note
    from surfid.pipeline import _Collector

    log, _ = synthetic_log(robot, "plane", duration=6.0)
    q = np.array(log.q)
    q[300] = np.nan
    log = replace(log, q=q, valid=None, notes=(Note(kind="repair", message="file.txt:12: "
                                                    "repaired a time stamp", line=12),))
    col = _Collector()
    analyse_logs([log], robot, kinds=["plane"], collector=col)
    kinds = [(n["kind"], n["step"]) for n in col.notes]
    assert ("repair", "ingest") in kinds  # the reader's note
    assert ("invalid", "read") in kinds  # 1 invalid sample left out
    assert ("repair", "wrench") in kinds  # bias drift removed
    assert any(n.get("line") == 12 for n in col.notes)


def test_patches_of_one_plane_are_merged(robot):
    """Two contacts far apart on the same board give one plane, not two."""
    from surfid.pipeline import _Collector

    a, truth = synthetic_log(robot, "plane", duration=6.0, seed=1)
    b, _ = synthetic_log(robot, "plane", duration=6.0, seed=2)
    # second run: the same path shifted 150 mm along the board (base x), disjoint from the first
    from surfid.robot import forward_kinematics, inverse_kinematics

    f = forward_kinematics(robot, b.q)
    f[:, 0, 3] += 0.15
    q2, ok, _ = inverse_kinematics(robot, f).select(seed=b.q, require_limits=False)
    assert ok.all()
    from dataclasses import replace

    b = replace(b, q=q2, valid=None)
    col = _Collector()
    data, _, _ = analyse_logs([a, b], robot, kinds=["plane"], collector=col)
    assert len(data.fits) == 1
    assert data.fits[0].n_inliers > 0.95 * data.points_base.shape[0]
    assert np.degrees(np.arccos(abs(data.fits[0].model.normal @ truth.normal))) < 0.5


def test_autocorrelation_time_of_an_ar1_series():
    rng = np.random.default_rng(3)
    rho = 0.9
    e = rng.normal(size=200_000)
    x = np.empty_like(e)
    x[0] = e[0]
    for i in range(1, e.size):
        x[i] = rho * x[i - 1] + e[i]
    assert autocorrelation_time(x) == pytest.approx((1 + rho) / (1 - rho), rel=0.1)
    assert autocorrelation_time([1.0, 2.0]) == 1.0


def test_stderr_inflation_covers_the_errors(robot):
    """With correlated noise the reported standard errors are not over-confident."""
    from surfid.fit.local import local_parameters

    log, truth = synthetic_log(robot, "plane", duration=12.0, seed=5)
    data, _, _ = analyse_logs([log], robot, kinds=["plane"])
    fit = data.fits[0]
    assert data.stderr_inflation[0] > 2.0
    err = local_parameters(truth, fit.frame) - local_parameters(fit.model, fit.frame)
    se = np.array([fit.stderr[k] for k in fit.param_names])
    assert np.all(np.abs(err) < 4 * se), (err, se)


def test_reselection_prefers_a_plane_over_a_flat_cylinder():
    """A cylinder of ~20 m radius on a slightly bowed, correlated board becomes a plane."""
    from surfid.fit import fit_cylinder
    from surfid.fit.probing import reselect_models

    rng = np.random.default_rng(0)
    m = 3000
    s = np.linspace(0.0, 1.0, m)
    x, y = 0.15 * np.cos(2 * np.pi * s), 0.05 * np.sin(2 * np.pi * s)
    smooth = np.ones(25) / 5
    z = 6e-4 * ((x / 0.15) ** 2 + (y / 0.05) ** 2) + np.convolve(rng.normal(0, 3e-4, m), smooth,
                                                                  "same")
    pts = np.column_stack([x, y, z])
    nrm = np.column_stack([rng.normal(0, 0.05, m), rng.normal(0, 0.05, m), np.ones(m)])
    cyl = fit_cylinder(pts, nrm, distance_threshold=4e-3, angle_threshold=math.radians(25), rng=0)
    assert cyl.model.radius > 5.0  # the fitter alone takes the bow for curvature
    notes: list = []
    opts = FitOptions()
    [out] = reselect_models([cyl], pts, nrm, np.ones(m), s * 10.0, np.zeros(m, int),
                            kinds=["plane", "cylinder", "sphere"],
                            distance_threshold=opts.distance_threshold,
                            angle_threshold=opts.angle_threshold, min_inliers=opts.min_inliers,
                            seed=0, notes=notes)
    assert out.kind == "plane"
    assert out.n_inliers == m
    assert "a plane explain(s) its 3000 points better than the cylinder" in notes[0].message


def test_source_date_epoch_makes_outputs_reproducible(robot, repo_dir, tmp_path, monkeypatch):
    # SOURCE_DATE_EPOCH (reproducible-builds convention): the creation time is that
    # instant and the step timings are left out, so two runs give the same bytes
    log = repo_dir / "sample_logs" / "thesis_plane.mat"
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "946684800")
    a = run_fit(log, tmp_path / "a", robot=robot)
    run_fit(log, tmp_path / "b", robot=robot)
    assert a.report["created_utc"] == "2000-01-01T00:00:00+00:00"
    assert a.report["timing_s"] == {}
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir()) and "report.json" in names
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "yesterday")
    with pytest.raises(PipelineError, match="SOURCE_DATE_EPOCH: expected whole seconds"):
        run_fit(log, tmp_path / "c", robot=robot)
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("name", ["thesis_cylinder.txt", "thesis_plane.mat", "plane_touch.plog"])
def test_report_says_when_the_log_was_recorded(name, robot, repo_dir):
    # the simulator stamps its logs "started 2000-10-03T10:15:00" (surfid.sim.simulate.STARTED)
    # in each format's own header field; report.json's input.started carries it
    from surfid.sim.simulate import STARTED

    rep = identify(repo_dir / "sample_logs" / name, robot=robot, kinds=["plane"])
    assert rep.report["input"]["started"] == STARTED


def test_report_started_is_null_without_a_header_date(robot, tmp_path):
    path = tmp_path / "plane.txt"
    write_synthetic(path, robot, "plane", duration=8.0)
    text = "".join(ln for ln in path.read_text().splitlines(keepends=True)
                   if not ln.lstrip("% ").startswith(("started", "start", "date")))
    path.write_text(text)
    assert identify(path, robot=robot, kinds=["plane"]).report["input"]["started"] is None
