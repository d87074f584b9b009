"""Pipeline files: the bundled ones load; each invalid key gets a message naming it."""

from __future__ import annotations

from pathlib import Path

import pytest

from surfid.batch import (
    PipelineFileError,
    discover_sessions,
    load_pipeline,
    session_id,
)
from surfid.errors import PipelineError

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["lab_session.toml", "fit_only.toml"])
def test_bundled_pipelines_load(name):
    pipe = load_pipeline(REPO / "pipelines" / name)
    assert pipe.steps[0] in ("ingest", "fit")
    assert "fit" in pipe.steps
    assert pipe.robot_for("any/where/run.txt") == "irb2000"
    assert len(pipe.sha256) == 64


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "p.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "[pipeline]\nsteps = ['fit', 'dance']\n",
            r"p\.toml: pipeline\.steps: expected a list of 'ingest', 'payload', 'fit', "
            r"'workcell', got 'dance'",
        ),
        ("[pipeline]\nsteps = []\n", r"pipeline\.steps: expected a non-empty list"),
        ("[pipeline]\nsteps = ['workcell']\n", r"pipeline\.steps: expected 'fit' when"),
        (
            "[fit]\nkinds = ['plane', 'cone']\n",
            r"fit\.kinds: expected a list of 'plane', 'cylinder', 'sphere', got 'cone'",
        ),
        ("[fit]\nseed = -1\n", r"fit\.seed: expected a non-negative integer, got -1"),
        ("[fit]\nseed = 'zero'\n", r"fit\.seed: expected a non-negative integer"),
        (
            "[fit]\nnominal = 'missing.toml'\n",
            r"fit\.nominal: expected an existing file",
        ),
        (
            "[fit]\nkind = ['plane']\n",
            r"fit\.kind: expected one of kinds, seed, nominal, .*, got an unknown key",
        ),
        (
            "[ingest]\ntime_repair = 'fix'\n",
            r"ingest\.time_repair: expected one of 'error', 'split', 'repair', "
            r"got 'fix'",
        ),
        (
            "[ingest]\nskip_bad_lines = 1\n",
            r"ingest\.skip_bad_lines: expected true or false",
        ),
        (
            "[input]\nformats = ['exc', 'xls']\n",
            r"input\.formats: expected a list of .*'xls'",
        ),
        (
            "[input]\npatterns = ['../*.txt']\n",
            r"input\.patterns: expected relative globs",
        ),
        (
            "[input]\npatterns = 7\n",
            r"input\.patterns: expected a list of strings, got 7",
        ),
        (
            "[[robot]]\npattern = '**'\nfile = 'cells/none.toml'\n",
            r"robot\[0\]\.file: expected an existing robot TOML",
        ),
        (
            "[[robot]]\npattern = '**'\n",
            r"robot\[0\]\.file: expected a bundled robot name",
        ),
        ("robot = 'irb2000'\n", r"p\.toml: robot: expected an array of tables"),
        ("format_version = 2\n", r"format_version: expected 1, got 2"),
        ("[outputs]\n", r"p\.toml: outputs: expected one of format_version, pipeline"),
        ("[pipeline\n", r"p\.toml: not a valid TOML file"),
        ("[fit]\nflatness_tolerance_mm = -1\n",
         r"fit\.flatness_tolerance_mm: expected a positive number"),
    ],
)
def test_invalid_pipeline_names_file_key_and_expectation(tmp_path, text, match):
    path = _write(tmp_path, text)
    with pytest.raises(PipelineFileError, match=match) as info:
        load_pipeline(path)
    assert info.value.path == str(path.resolve())
    assert isinstance(info.value, PipelineError)


def test_missing_pipeline_file(tmp_path):
    with pytest.raises(
        PipelineFileError, match=r"nope\.toml: cannot read the pipeline"
    ):
        load_pipeline(tmp_path / "nope.toml")


def test_robot_rules_first_match_wins_and_paths_resolve(tmp_path):
    (tmp_path / "cells").mkdir()
    cell = tmp_path / "cells" / "b.toml"
    cell.write_text("# not parsed by load_pipeline\n")
    path = _write(tmp_path, "[[robot]]\npattern = 'cell_b/**'\nfile = 'cells/b.toml'\n")
    pipe = load_pipeline(path)
    assert pipe.robot_for("cell_b/day1/run.txt") == str(cell)
    assert pipe.robot_for("cell_a/run.txt") == "irb2000"


def test_discovery_globs_hidden_files_and_outdir(tmp_path):
    root = tmp_path / "lab"
    for rel in (
        "a.txt",
        "d1/b.TXT",
        "d1/deep/c.plog",
        "d1/notes/x.txt",
        ".hidden/y.txt",
        "d1/.z.txt",
        "d2/readme.md",
        "out/sessions/s.txt",
    ):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text("x")
    path = _write(
        tmp_path,
        "[input]\npatterns = ['*.txt', 'd1/**/*.plog']\nexclude = ['**/notes/**']\n",
    )
    tasks = discover_sessions([root], load_pipeline(path), root / "out")
    assert sorted(t.key for t in tasks) == ["a.txt", "d1/b.TXT", "d1/deep/c.plog"]
    assert [t.session_id for t in tasks] == sorted(t.session_id for t in tasks)
    # two input folders: keys are prefixed with the folder names
    other = tmp_path / "lab2"
    (other / "a.txt").parent.mkdir()
    (other / "a.txt").write_text("x")
    tasks = discover_sessions([root, other], load_pipeline(path), tmp_path / "o")
    assert "lab2/a.txt" in {t.key for t in tasks}
    with pytest.raises(PipelineError, match="input folder does not exist"):
        discover_sessions([tmp_path / "none"], load_pipeline(path), tmp_path / "o")


def test_session_ids_are_stable_and_distinct():
    assert session_id("day1/run 01.txt") == session_id("day1/run 01.txt")
    assert session_id("day1/Run.txt") != session_id("day1/run.txt")
    assert session_id("a/b.txt") != session_id("a__b.txt")
    assert session_id("day1/run 01.txt").startswith("day1__run_01.txt-")


@pytest.mark.parametrize(
    ("pattern", "path", "match"),
    [
        ("*.txt", "a.txt", True),
        ("*.txt", "d/e/a.txt", True),  # no "/": any folder
        ("d/*.txt", "d/e/a.txt", False),
        ("d/**/*.txt", "d/a.txt", True),
        ("d/**/*.txt", "d/e/f/a.txt", True),
        ("run_[0-9].log", "x/run_7.log", True),
        ("run_[!0-9].log", "x/run_7.log", False),
        ("run_?.log", "run_12.log", False),
        ("**", "any/thing", True),
        ("a[.txt", "a[.txt", True),  # an unclosed bracket is literal
    ],
)
def test_glob_semantics(pattern, path, match):
    from surfid.batch.pipeline_file import glob_match

    assert glob_match(pattern, path) is match


def test_fit_step_takes_the_systematic_floor(tmp_path, robot):
    path = _write(tmp_path, "[fit]\nflatness_tolerance_mm = 0.5\nmax_radius_m = 20.0\n")
    opts = load_pipeline(path).fit.options()
    assert opts.flatness_tolerance == pytest.approx(0.5e-3)
    assert opts.max_radius == pytest.approx(20.0)
    # a stated floor is absolute: the robot's relative term is not added
    # (issue 12 item 2), so the floor is 0.5 mm over any chord
    cell = opts.with_floor_from(robot)
    assert cell.flatness_tolerance == pytest.approx(0.5e-3)
    assert cell.flatness_relative is None
    # absent: the robot description decides (FitOptions.with_floor_from)
    default = load_pipeline(_write(tmp_path, "[fit]\n")).fit.options()
    assert default.flatness_tolerance is None and default.max_radius is None
    cell = default.with_floor_from(robot)
    assert cell.flatness_tolerance == robot.accuracy.flatness
    assert cell.flatness_relative == robot.accuracy.flatness_relative
