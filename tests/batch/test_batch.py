"""``surfid batch`` on a real Dask LocalCluster: fault isolation, summary, resuming."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import pandas as pd
import pytest

from surfid.batch import (
    SessionResult,
    dask_client,
    discover_sessions,
    execute,
    file_sha256,
    load_pipeline,
    run_batch,
    verify_session,
)
from surfid.cli import main

from .conftest import BAD, SESSIONS, copy_tree, normalize, tree_bytes


def _reports(out: Path) -> dict[str, dict]:
    return {
        p.parent.name: json.loads(p.read_bytes())
        for p in sorted((out / "sessions").glob("*/report.json"))
    }


def _failures(out: Path) -> list[dict[str, str]]:
    with open(out / "failures.csv", newline="") as f:
        return list(csv.DictReader(f))


def test_failures_are_isolated_and_listed(first_run):
    out, result = first_run.out, first_run.result
    assert result.count("done") == len(SESSIONS)
    assert result.n_failed == len(BAD) and not result.ok
    failures = _failures(out)
    assert sorted(r["input"] for r in failures) == sorted(BAD)
    for r in failures:
        assert r["error"] and "\n" not in r["error"]
        log = (out / r["log"]).read_text()
        assert "Traceback" in log and r["error"] in log
        assert not (out / "sessions" / r["session"]).exists()  # nothing half-written
    by_input = {r["input"]: r["error"] for r in failures}
    assert "not a recognised log" in by_input[BAD[0]]
    assert BAD[1] in by_input[BAD[1]]  # the message names the file
    assert (
        "detected format 'session', but this pipeline accepts only exc, mat, plog"
        in (by_input[BAD[2]])
    )


def test_session_folders_are_complete_and_verified(first_run):
    out, result = first_run.out, first_run.result
    folders = sorted(p.name for p in (out / "sessions").iterdir())
    assert folders == sorted(
        s.session_id for s in result.sessions if s.status == "done"
    )
    for s in result.sessions:
        if s.status != "done":
            continue
        folder = out / "sessions" / s.session_id
        m = json.loads((folder / "manifest.json").read_bytes())
        assert m["input"]["sha256"] == file_sha256(s.input_path)
        assert {"report.json", "session.mcap", "payload.json", "cell.toml"} <= set(
            m["outputs"]
        )
        assert set(m["steps"]) == {"ingest", "payload", "fit"}
        assert (
            verify_session(
                folder,
                input_sha256=m["input"]["sha256"],
                pipeline_sha256=m["pipeline_sha256"],
                robot_sha256=m["robot_sha256"],
            )
            == m
        )
    cell = (out / "workcell" / "cell.toml").read_text()
    assert cell.count("[[object]]") == sum(
        len(r["surfaces"]) for r in _reports(out).values()
    )


def test_summary_matches_the_session_reports(archive, first_run):
    out = first_run.out
    df = pd.read_parquet(out / "summary.parquet")
    csv_df = pd.read_csv(out / "summary.csv")
    assert list(csv_df.columns) == list(df.columns) and len(csv_df) == len(df)
    reports = _reports(out)
    assert len(reports) == len(SESSIONS)
    assert len(df) == sum(max(len(r["surfaces"]), 1) for r in reports.values())
    kinds = set()
    for sid, report in reports.items():
        rows = df[df["session"] == sid].sort_values("surface")
        key = Path(report["input"]["path"]).relative_to(archive).as_posix()
        assert (rows["input"] == key).all()
        assert (rows["warnings"] == len(report["warnings"])).all()
        for (_, row), surf in zip(rows.iterrows(), report["surfaces"], strict=True):
            kinds.add(surf["kind"])
            assert row["kind"] == surf["kind"]
            assert row["n_inliers"] == surf["n_inliers"]
            assert row["rms_m"] == pytest.approx(surf["rms_m"], rel=1e-12)
            for k, v in surf["stderr"].items():
                if isinstance(v, float):
                    assert row[f"stderr_{k}"] == pytest.approx(v, rel=1e-12)
            if surf["kind"] == "plane":
                assert [
                    row["normal_x"],
                    row["normal_y"],
                    row["normal_z"],
                ] == pytest.approx(surf["normal"], rel=1e-12)
    assert kinds and kinds <= {
        "plane",
        "cylinder",
        "sphere",
    }  # (model choice: the fitter's)
    # the CSV holds the same numbers
    assert csv_df["rms_m"].to_numpy() == pytest.approx(
        df["rms_m"].to_numpy(), rel=1e-15
    )

    html = (out / "index.html").read_text()
    for sid in reports:  # (report.html is not written by this pipeline: the manifest)
        assert f'href="sessions/{sid}/manifest.json"' in html
    for r in _failures(out):
        assert f'href="{r["log"]}"' in html
    assert "data:image/png;base64," in html
    assert "http://" not in html and "https://" not in html  # offline


def test_rerun_skips_then_redoes_what_changed(
    archive, first_run, pipeline_file, scheduler, tmp_path
):
    src = copy_tree(archive, tmp_path / "archive")
    out = copy_tree(first_run.out, tmp_path / "out")
    # (failures rerun: their messages name the copied archive)
    again = run_batch(
        [src],
        pipeline_file,
        out,
        scheduler=scheduler,
        progress=False,
        retry_failed=True,
    )
    assert again.count("skipped") == len(SESSIONS) and again.count("done") == 0
    assert again.n_failed == len(BAD)
    before = tree_bytes(out)
    again = run_batch([src], pipeline_file, out, scheduler=scheduler, progress=False)
    assert again.count("skipped") == len(SESSIONS)
    assert tree_bytes(out) == before  # idempotent, byte for byte
    # unchanged failures are reported again without rerunning them, unless asked
    assert sorted(s.key for s in again.sessions if s.known) == sorted(BAD)
    retried = run_batch(
        [src],
        pipeline_file,
        out,
        scheduler=scheduler,
        progress=False,
        retry_failed=True,
    )
    assert retried.n_failed == len(BAD) and not any(s.known for s in retried.sessions)
    assert tree_bytes(out) == before

    # corrupt one output, repair the truncated file, change one input
    sid = {s.key: s.session_id for s in again.sessions}
    victim = out / "sessions" / sid[SESSIONS[0][0]] / "session.mcap"
    victim.write_bytes(b"corrupt")
    shutil.copyfile(src / SESSIONS[1][0], src / BAD[1])
    third = run_batch([src], pipeline_file, out, scheduler=scheduler, progress=False)
    status = {s.key: s.status for s in third.sessions}
    assert status == {
        SESSIONS[0][0]: "done",
        SESSIONS[1][0]: "skipped",
        SESSIONS[2][0]: "skipped",
        BAD[0]: "failed",
        BAD[1]: "done",
        BAD[2]: "failed",
    }
    assert normalize("x/session.mcap", victim.read_bytes()) != b"corrupt"
    assert sorted(p.stem for p in (out / "logs").iterdir()) == sorted(
        sid[k] for k in (BAD[0], BAD[2])
    )
    assert len(_failures(out)) == 2
    assert not [p for p in (out / "sessions").iterdir() if p.name.startswith(".")]


def _crash_or_stub(task):
    """Kill the worker process on the garbage file; a quick stub result otherwise."""
    if task.key == BAD[0]:
        os._exit(13)
    return SessionResult(
        session_id=task.session_id,
        key=task.key,
        input_path=task.input_path,
        status="done",
    )


def test_worker_crash_is_recorded_and_the_batch_goes_on(
    archive, pipeline_file, tmp_path
):
    tasks = discover_sessions([archive], load_pipeline(pipeline_file), tmp_path / "out")
    with dask_client(jobs=2) as client:
        results = execute(client, tasks, function=_crash_or_stub)
    by_key = {r.key: r for r in results}
    assert sorted(by_key) == sorted(t.key for t in tasks)
    assert by_key[BAD[0]].status == "failed"
    assert "the worker process died while processing this file" in by_key[BAD[0]].error
    assert all(r.status == "done" for k, r in by_key.items() if k != BAD[0]), results


def test_cli_on_a_local_cluster(archive, first_run, pipeline_file, tmp_path):
    from click.testing import CliRunner

    out = copy_tree(first_run.out, tmp_path / "out")
    res = CliRunner().invoke(
        main,
        [
            "batch",
            str(archive),
            "-p",
            str(pipeline_file),
            "-o",
            str(out),
            "--jobs",
            "2",
        ],
    )
    assert res.exit_code == 3, res.output
    assert f"done=0 failed={len(BAD)} skipped={len(SESSIONS)}" in res.stderr  # the bar
    assert f"{len(SESSIONS) + len(BAD)} sessions: 0 done, {len(SESSIONS)} skipped" in (
        res.stderr
    )
    assert "failures.csv" in res.stderr
    # nothing failed: exit status 0
    good = tmp_path / "good"
    shutil.copytree(
        archive, good, ignore=shutil.ignore_patterns("garbage*", "trunc*", "notes*")
    )
    res = CliRunner().invoke(
        main,
        [
            "batch",
            str(good),
            "-p",
            str(pipeline_file),
            "-o",
            str(out),
            "--jobs",
            "1",
            "--no-progress",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "surfid batch:" not in res.stderr  # no bar
    assert f"{len(SESSIONS)} sessions: 0 done, {len(SESSIONS)} skipped" in res.stderr


def test_bad_pipeline_is_a_one_line_error(archive, tmp_path):
    from click.testing import CliRunner

    p = tmp_path / "p.toml"
    p.write_text("[fit]\nkinds = ['cone']\n")
    res = CliRunner().invoke(
        main, ["batch", str(archive), "-p", str(p), "-o", str(tmp_path / "out")]
    )
    assert res.exit_code == 1
    assert (
        "fit.kinds: expected a list of 'plane', 'cylinder', 'sphere', got 'cone'"
        in (res.stderr)
    )
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("steps", ['["fit"]', '["ingest", "fit"]'])
def test_ingest_defect_handling_reaches_the_fit(steps, repo_dir, tmp_path):
    # a log with a short data line: with [ingest] skip_bad_lines the fit step reads it
    # the same way (and, after an ingest step, does not read it again); without, it fails
    from surfid.batch.session import run_session

    text = (repo_dir / "sample_logs" / "multi.txt").read_text().splitlines(keepends=True)
    data = [i for i, ln in enumerate(text) if ln.strip() and not ln.startswith("%")]
    bad = data[len(data) // 3]
    text[bad] = " ".join(text[bad].split()[:-2]) + "\n"
    archive = tmp_path / "archive"
    archive.mkdir()
    (archive / "multi_bad.txt").write_text("".join(text))
    base = (repo_dir / "pipelines" / "fit_only.toml").read_text()
    base = base.replace('steps = ["fit"]', f"steps = {steps}")
    base = base.replace("seed = 0\n", "seed = 0\nwrite_mesh = false\nwrite_mcap = false\n"
                        "write_html = false\n")
    for skip, status in ((False, "failed"), (True, "done")):
        pipe = tmp_path / f"p_{skip}.toml"
        pipe.write_text(base + f"\n[ingest]\nskip_bad_lines = {str(skip).lower()}\n"
                        "write_session = false\n")
        [task] = discover_sessions([archive], load_pipeline(pipe), tmp_path / f"out_{skip}")
        result = run_session(task)
        assert result.status == status, result.error
        if skip:
            report = json.loads((tmp_path / f"out_{skip}" / "sessions" / task.session_id
                                 / "report.json").read_text())
            assert [w["line"] for w in report["warnings"] if w["kind"] == "skip"] == [bad + 1]
        else:
            assert f"multi_bad.txt:{bad + 1}:" in result.error


def test_fit_only_sessions_take_their_time_from_the_log_header(repo_dir, tmp_path):
    # a fit-only pipeline reads the log once too, so the session's time comes from
    # the header (the drift plot of index.html), not from the file's mtime
    from surfid.batch.session import run_session
    from surfid.sim.simulate import STARTED

    archive = tmp_path / "archive"
    archive.mkdir()
    shutil.copy(repo_dir / "sample_logs" / "thesis_plane.mat", archive / "plane.mat")
    text = (repo_dir / "pipelines" / "fit_only.toml").read_text().replace(
        "seed = 0\n", "seed = 0\nwrite_mesh = false\nwrite_mcap = false\nwrite_html = false\n")
    pipe = tmp_path / "fit_only.toml"
    pipe.write_text(text)
    [task] = discover_sessions([archive], load_pipeline(pipe), tmp_path / "out")
    result = run_session(task)
    assert result.status == "done", result.error
    manifest = json.loads((tmp_path / "out" / "sessions" / task.session_id
                           / "manifest.json").read_text())
    assert json.dumps(manifest).count(STARTED) >= 1
    assert '"time_source": "header"' in json.dumps(manifest)
