"""`surfid fit`: outputs, --json against the schema, errors as one line, lazy imports."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from surfid.cli import main
from tests.report.synth import write_synthetic


@pytest.fixture(scope="module")
def plane_log(robot, tmp_path_factory):
    path = tmp_path_factory.mktemp("fitcli") / "plane.txt"
    truth = write_synthetic(path, robot, "plane", duration=8.0)
    return path, truth


@pytest.fixture(scope="module")
def json_run(plane_log, tmp_path_factory):
    from click.testing import CliRunner

    out = tmp_path_factory.mktemp("fitcli_out") / "out"
    res = CliRunner().invoke(main, ["fit", str(plane_log[0]), "-o", str(out), "--json",
                                    "--kinds", "plane,sphere", "--seed", "3"])
    return res, out


def test_json_output_validates_against_the_docs_schema(json_run, repo_dir):
    import jsonschema
    res, out = json_run
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    schema = json.loads((repo_dir / "docs" / "report.schema.json").read_text(encoding="utf-8"))
    jsonschema.Draft202012Validator(schema).validate(report)
    assert report["settings"]["kinds"] == ["plane", "sphere"]
    assert report["settings"]["seed"] == 3
    assert json.loads((out / "report.json").read_text(encoding="utf-8")) == report


def test_outputs_written(json_run):
    _res, out = json_run
    names = {p.name for p in out.iterdir()}
    assert {"report.json", "report.html", "surfaces.glb", "surfaces.ply", "surfaces.stl",
            "contacts.ply", "scene.mcap", "cell.toml", "cell.mod", "cell_tf.yaml"} <= names
    assert not any(p.name.startswith(".") for p in out.parent.iterdir())


def test_human_summary_in_mm_and_degrees(plane_log, tmp_path, runner):
    res = runner.invoke(main, ["fit", str(plane_log[0]), "-o", str(tmp_path / "o"),
                               "--kinds", "plane"])
    assert res.exit_code == 0, res.output
    assert "mm and degrees" in res.output
    assert "plane_0: plane" in res.output and "°" in res.output and "offset" in res.output
    assert "outputs in" in res.output
    assert "flat to " in res.output and "mm (peak to valley), RMS" in res.output


def test_floor_options_reach_the_report(plane_log, tmp_path, runner):
    res = runner.invoke(main, ["fit", str(plane_log[0]), "-o", str(tmp_path / "o"), "--json",
                               "--kinds", "plane,cylinder", "--flatness-tolerance", "0.5",
                               "--max-radius", "20"])
    assert res.exit_code == 0, res.output
    settings = json.loads(res.output)["settings"]
    assert settings["flatness_tolerance_m"] == pytest.approx(0.5e-3)
    assert settings["max_radius_m"] == pytest.approx(20.0)
    # a stated tolerance is the floor in absolute terms: no relative term
    # (issue 12 item 2, the lead's decision; it was the robot's 1 % before)
    assert settings["flatness_relative"] is None
    # without the options: the robot description's [accuracy] (1 mm, 1 %, no radius limit)
    res = runner.invoke(main, ["fit", str(plane_log[0]), "-o", str(tmp_path / "p"), "--json",
                               "--kinds", "plane"])
    settings = json.loads(res.output)["settings"]
    assert settings["flatness_tolerance_m"] == pytest.approx(1e-3)
    assert settings["flatness_relative"] == pytest.approx(0.002)
    assert settings["max_radius_m"] is None
    bad = runner.invoke(main, ["fit", str(plane_log[0]), "-o", str(tmp_path / "q"),
                               "--flatness-tolerance", "-1"])
    assert bad.exit_code != 0 and "--flatness-tolerance" in bad.output


def test_unrecognised_input_is_one_line(tmp_path, runner):
    bad = tmp_path / "notes.txt"
    bad.write_text("this is not a probing log\n")
    res = runner.invoke(main, ["fit", str(bad), "-o", str(tmp_path / "o")])
    assert res.exit_code == 1
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: ")
    assert "notes.txt: not a recognised log" in lines[0]
    assert "Traceback" not in res.output
    assert not (tmp_path / "o").exists()


def test_bad_kinds_is_a_usage_error(plane_log, tmp_path, runner):
    res = runner.invoke(main, ["fit", str(plane_log[0]), "-o", str(tmp_path / "o"),
                               "--kinds", "plane,torus"])
    assert res.exit_code == 2
    assert "Invalid value for '--kinds'" in res.output


def test_existing_output_folder(plane_log, tmp_path, runner):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keep.txt").write_text("x")
    res = runner.invoke(main, ["fit", str(plane_log[0]), "-o", str(out)])
    assert res.exit_code == 1
    assert "exists and is not empty (use --overwrite" in res.output
    assert (out / "keep.txt").exists()


def test_bad_nominal_is_one_line(plane_log, tmp_path, runner):
    nominal = tmp_path / "nominal.toml"
    nominal.write_text('[[surface]]\nkind = "cone"\n')
    res = runner.invoke(main, ["fit", str(plane_log[0]), "-o", str(tmp_path / "o"),
                               "--nominal", str(nominal)])
    assert res.exit_code == 1
    assert "nominal.toml: surface[0].kind: expected 'plane', 'cylinder' or 'sphere'" in res.output


def test_no_contact_fails_clearly(robot, tmp_path, runner):
    log = tmp_path / "air.txt"
    write_synthetic(log, robot, "plane", duration=4.0, force=0.3)
    res = runner.invoke(main, ["fit", str(log), "-o", str(tmp_path / "o")])
    assert res.exit_code == 1
    assert "no contact found" in res.output
    assert not (tmp_path / "o").exists()


def test_module_imports_nothing_heavy():
    code = ("import sys, surfid.cli.fit, surfid.cli.workcell; "
            "print(sorted(m for m in ('numpy', 'scipy', 'trimesh', 'open3d', 'matplotlib') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_help_lists_options(runner):
    res = runner.invoke(main, ["fit", "--help"])
    assert res.exit_code == 0
    for opt in ("--robot", "--kinds", "--nominal", "--seed", "--json", "--overwrite", "--format"):
        assert opt in res.output


def test_session_file_input_uses_its_robot(robot, tmp_path, runner):
    """A session file is read as it is; without --robot its stored description is used."""
    from surfid.io.session_file import write_session
    from tests.report.synth import synthetic_log

    log, truth = synthetic_log(robot, "plane", duration=6.0)
    session = tmp_path / "plane.mcap"
    write_session(log, session, robot)
    res = runner.invoke(main, ["fit", str(session), "-o", str(tmp_path / "o"), "--json",
                               "--kinds", "plane"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report["input"]["format"] == "session"
    assert report["robot"]["name"] == robot.name
    [s] = report["surfaces"]
    assert abs(sum(a * b for a, b in zip(s["normal"], truth.normal, strict=True))) > 0.9999


def test_defect_handling_as_in_ingest(plane_log, tmp_path, runner):
    # a data line with a field missing: refused with its line number, like surfid ingest;
    # --skip-bad-lines skips it and the report says so
    src = plane_log[0].read_text().splitlines(keepends=True)
    data = [i for i, ln in enumerate(src) if ln.strip() and not ln.startswith("%")]
    bad = data[len(data) // 2]
    src[bad] = " ".join(src[bad].split()[:-1]) + "\n"
    log = tmp_path / "bad.txt"
    log.write_text("".join(src))
    res = runner.invoke(main, ["fit", str(log), "-o", str(tmp_path / "a"), "--kinds", "plane"])
    assert res.exit_code != 0
    assert f"bad.txt:{bad + 1}: expected 13 fields" in res.output
    assert not (tmp_path / "a").exists()
    res = runner.invoke(main, ["fit", str(log), "-o", str(tmp_path / "b"), "--kinds", "plane",
                               "--skip-bad-lines", "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    skips = [w for w in report["warnings"] if w["kind"] == "skip" and w["step"] == "ingest"]
    assert [w["line"] for w in skips] == [bad + 1]
