"""The pipeline reports normals that disagree with the points (issue 12, item 4).

A simulated one-way raster over a small part of the 600 mm sphere (three
100 mm lines, all swept upwards, friction mu = 0.1). With friction the
thesis' controller leaves the tool leaning by atan(mu) = 5.7° along the
sliding direction, the same way on every line, so tool-axis normals
(``estimator="tool"``) are tilted systematically: the report must say so on
the surface (a warning naming it, the statistic and what moved;
``normals_check.flagged`` in its entry). Force normals with the friction left
in (``remove_friction=False``) lean by the whole friction angle, atan(0.1) =
5.7°, far beyond the sensor offset's modelled uncertainty: they are flagged
and down-weighted too, and the widened stderr covers the truth. With the
default normals (friction turned out by the per-run friction angle) nothing
is flagged; the simulated bias drift may open a gap at the noise level that
the sensor offset's modelled uncertainty explains, which is an info note, not
a warning.
"""

from __future__ import annotations

import pytest

from surfid.pipeline import FitOptions, identify


@pytest.fixture(scope="module")
def one_way_raster(robot):
    from surfid.sim import load_scene, raster_trajectory, simulate_probing

    traj = raster_trajectory(robot, n_lines=3, line_directions=[[0.0, 0.0, 1.0]] * 3,
                             speed=0.02)
    res = simulate_probing(robot, load_scene("sphere", robot), traj, rng=0, duration=40.0)
    return res.log


def _report(robot, log, **opts):
    return identify("one_way_raster.txt", robot=robot, kinds=["plane", "cylinder", "sphere"],
                    logs=[log], options=FitOptions(**opts)).report


def _notes(report, text):
    return [w for w in report["warnings"] if text in w["message"]]


def test_tilted_tool_axis_normals_are_reported(robot, one_way_raster):
    from surfid.report.schema import validate_report

    report = _report(robot, one_way_raster, estimator="tool")
    validate_report(report)
    [surface] = report["surfaces"]
    check = surface["normals_check"]
    assert check["flagged"] and check["p_value"] < 0.01 and check["dof"] >= 2
    assert check["sigma_n_factor"] > 1.0 and check["tau"] > 5.0  # correlated along the path
    [note] = _notes(report, "normals disagree with its points")
    assert note["kind"] == "warning"
    assert note["message"].startswith(f"surface 0 ({surface['kind']}): ")
    assert f"χ² = {check['statistic']:.1f} on {check['dof']} dof" in note["message"]
    assert "down-weighted" in note["message"] and "stated stderr" in note["message"]


def test_friction_left_in_force_normals_is_recorded(robot, one_way_raster):
    report = _report(robot, one_way_raster, estimator="force", remove_friction=False)
    [sphere] = report["surfaces"]
    assert sphere["kind"] == "sphere"
    check = sphere["normals_check"]
    assert check["flagged"] and not check["systematic"] and check["sigma_n_factor"] > 1.0
    [note] = _notes(report, "normals disagree with its points")
    assert note["kind"] == "warning" and note["message"].startswith("surface 0 (sphere): ")
    # and the stated uncertainty covers the truth (radius 600 mm)
    assert abs(sphere["radius_m"] - 0.6) <= 2.0 * sphere["stderr"]["radius_m"]


def test_default_normals_agree(robot, one_way_raster):
    report = _report(robot, one_way_raster)
    [sphere] = report["surfaces"]
    assert sphere["kind"] == "sphere"
    assert not sphere["normals_check"]["flagged"]
    assert sphere["normals_check"]["sigma_n_factor"] == 1.0
    assert not [w for w in _notes(report, "normals disagree") if w["kind"] == "warning"]
    assert abs(sphere["radius_m"] - 0.6) <= 2.0 * sphere["stderr"]["radius_m"]
