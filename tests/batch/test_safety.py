"""``surfid batch`` keeps its inputs safe, never hangs, and reports what it skipped.

OUTDIR that is or holds an input folder is refused (a rerun, ``--prune`` and the
failure logs rewrite what is in it); OUTDIR inside an input folder is fine and
never read as input; a FIFO named like a log is skipped with a note, never
opened; a session running past ``[batch] session_timeout_s`` is stopped and
recorded; a fit that identifies no surface is a result; without ``-p`` the
bundled default pipeline runs.
"""

from __future__ import annotations

import csv
import hashlib
import os
import shutil
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from surfid.batch import (
    SessionResult,
    default_pipeline_path,
    discover_sessions,
    execute,
    load_pipeline,
    run_batch,
)
from surfid.batch.session import SessionTask, run_session
from surfid.cli import main
from surfid.errors import InputOverwriteError, PipelineError

from .conftest import REPO

FIT_FAST = "seed = 0\nwrite_mesh = false\nwrite_mcap = false\nwrite_html = false\n"


def _hashes(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _pipeline(tmp_path: Path, extra: str = "", base: str = "fit_only.toml") -> Path:
    text = (REPO / "pipelines" / base).read_text().replace("seed = 0\n", FIT_FAST)
    path = tmp_path / f"p{len(list(tmp_path.glob('p*.toml')))}.toml"
    path.write_text(text + extra)
    return path


def test_outdir_that_is_or_holds_an_input_folder_is_refused(tmp_path, runner):
    # before: `batch lab -o lab` deleted lab/logs/run1.log (a lab log named *.log)
    # while rewriting the failure logs, and --prune removed folders of lab/sessions/
    lab = tmp_path / "lab"
    (lab / "logs").mkdir(parents=True)
    (lab / "sessions" / "day1").mkdir(parents=True)
    (lab / "logs" / "run1.log").write_text("not a log\n")
    (lab / "sessions" / "day1" / "run2.txt").write_text("not a log either\n")
    before = _hashes(lab)
    pipe = _pipeline(tmp_path)
    for inputs, out in (([lab], lab), ([lab / "sessions"], lab), ([lab], tmp_path / "lab" / ".")):
        with pytest.raises(InputOverwriteError, match="input"):
            run_batch(inputs, pipe, out, jobs=1, progress=False, prune=True)
    res = runner.invoke(main, ["batch", str(lab), "-p", str(pipe), "-o", str(lab), "--prune"])
    assert res.exit_code == 1, res.output
    assert "is the input" in res.stderr and len(res.stderr.splitlines()) == 1
    assert _hashes(lab) == before
    assert sorted(p.name for p in lab.rglob("*")) == sorted(
        ["logs", "run1.log", "sessions", "day1", "run2.txt"])


def test_outdir_with_other_content_is_refused(tmp_path):
    lab = tmp_path / "lab"
    lab.mkdir()
    out = tmp_path / "mine"
    (out / "logs").mkdir(parents=True)
    (out / "logs" / "notes.log").write_text("my notes\n")
    with pytest.raises(PipelineError, match="is not the output folder of a surfid batch"):
        run_batch([lab], _pipeline(tmp_path), out, jobs=1, progress=False)
    assert (out / "logs" / "notes.log").read_text() == "my notes\n"


def test_outdir_inside_the_archive_is_never_read_nor_are_inputs_touched(
    robot, scheduler, tmp_path
):
    # OUTDIR inside the input folder, patterns that match its session.mcap outputs,
    # an old batch's output folder in the archive: reruns and --prune keep every input
    from tests.report.synth import write_synthetic

    lab = tmp_path / "lab"
    (lab / "day1").mkdir(parents=True)
    write_synthetic(lab / "day1" / "a.txt", robot, "plane", duration=3.0)
    write_synthetic(lab / "day1" / "b.txt", robot, "plane", duration=3.0, seed=1)
    old = lab / "old_batch"  # before: its session.mcap was taken as a session
    (old / "sessions" / "x").mkdir(parents=True)
    (old / ".lock").write_bytes(b"")
    shutil.copy(lab / "day1" / "a.txt", old / "sessions" / "x" / "copy.txt")
    pipe = _pipeline(
        tmp_path,
        base="lab_session.toml",
        extra="",
    )
    text = pipe.read_text()
    text = text.replace('steps = ["ingest", "payload", "fit", "workcell"]', 'steps = ["ingest"]')
    text = text.replace('patterns = ["*.txt", "*.log", "*.dat", "*.mat", "*.plog"]',
                        'patterns = ["*.txt", "*.mcap"]')
    text = text.replace('formats = ["exc", "mat", "plog"]', "formats = []")
    pipe.write_text(text)
    before = _hashes(lab)
    out = lab / "out"
    for _ in range(2):
        result = run_batch([lab], pipe, out, scheduler=scheduler, progress=False, prune=True)
        assert sorted(s.key for s in result.sessions) == ["day1/a.txt", "day1/b.txt"]
        assert result.ok, [s.error for s in result.sessions]
        assert any("old_batch: skipped: the output folder of another surfid batch" in n
                   for n in result.notes), result.notes
    after = {k: v for k, v in _hashes(lab).items() if not k.startswith("out/")}
    assert after == before
    assert len(list((out / "sessions").glob("*/session.mcap"))) == 2


def test_a_fifo_named_like_a_log_is_skipped_and_never_opened(tmp_path):
    # before: a worker blocked for ever hashing it
    lab = tmp_path / "lab"
    lab.mkdir()
    os.mkfifo(lab / "run.txt")
    (lab / "dangling.txt").symlink_to(lab / "gone.txt")
    notes: list[str] = []
    tasks = discover_sessions([lab], load_pipeline(_pipeline(tmp_path)), tmp_path / "out",
                              notes)
    assert tasks == []
    assert any("run.txt: skipped: a named pipe (FIFO), not a regular file" in n for n in notes)
    assert any("dangling.txt: skipped: cannot be read" in n for n in notes)
    # a worker handed one anyway refuses it at once
    pipe = load_pipeline(_pipeline(tmp_path))
    task = SessionTask(session_id="run.txt-0", key="run.txt", input_path=str(lab / "run.txt"),
                       robot="irb2000", robot_sha256="", outdir=str(tmp_path / "out"),
                       pipeline=pipe, pipeline_sha256=pipe.sha256)
    box: dict = {}
    t = threading.Thread(target=lambda: box.update(r=run_session(task)), daemon=True)
    t.start()
    t.join(20)
    assert not t.is_alive(), "run_session blocked on a FIFO"
    assert box["r"].status == "failed"
    assert "not a regular file (named pipe (FIFO))" in box["r"].error


def _sleep_on_b(task):
    """Hang on ``b.txt`` (a stand-in for a reader that never returns); stub otherwise."""
    if task.key == "b.txt":
        time.sleep(3600)
    return SessionResult(session_id=task.session_id, key=task.key,
                         input_path=task.input_path, status="done")


def test_a_hanging_session_times_out_and_the_batch_goes_on(scheduler, tmp_path):
    from distributed import Client

    lab = tmp_path / "lab"
    lab.mkdir()
    for name in ("a.txt", "b.txt", "c.txt"):
        (lab / name).write_text(f"{name}\n")
    out = tmp_path / "out"
    out.mkdir()
    tasks = discover_sessions([lab], load_pipeline(_pipeline(tmp_path)), out)
    t0 = time.perf_counter()
    with Client(scheduler) as client:
        results = execute(client, tasks, function=_sleep_on_b, timeout=3.0)
    seconds = time.perf_counter() - t0
    by_key = {r.key: r for r in results}
    assert by_key["a.txt"].status == by_key["c.txt"].status == "done"
    b = by_key["b.txt"]
    assert b.status == "failed" and b.timed_out and b.outcome == "timeout"
    assert "b.txt: timed out after 3 s and was stopped ([batch] session_timeout_s" in b.error
    assert seconds < 60, seconds
    print(f"timed-out batch of 3 sessions (timeout 3 s) took {seconds:.1f} s")


def test_session_timeout_from_the_pipeline_is_recorded_and_kept(
    repo_dir, scheduler, tmp_path
):
    lab = tmp_path / "lab"
    lab.mkdir()
    shutil.copy(repo_dir / "sample_logs" / "thesis_plane.mat", lab / "plane.mat")
    # 0.01 s: far shorter than reading and fitting any log, however fast the machine
    pipe = _pipeline(tmp_path, extra="\n[batch]\nsession_timeout_s = 0.01\n")
    out = tmp_path / "out"
    result = run_batch([lab], pipe, out, scheduler=scheduler, progress=False)
    [s] = result.sessions
    assert s.status == "failed" and s.timed_out, s.error
    with open(out / "failures.csv", newline="") as f:
        [row] = list(csv.DictReader(f))
    assert row["kind"] == "timeout" and row["timeout_s"] == "0.01"
    assert "timed out after 0.01 s" in row["error"]
    assert not (out / "sessions" / s.session_id).exists()
    assert not [p for p in out.rglob(".tmp-*")]
    again = run_batch([lab], pipe, out, scheduler=scheduler, progress=False)
    assert again.sessions[0].known and again.sessions[0].timed_out  # not rerun
    with open(out / "failures.csv", newline="") as f:
        assert [r["kind"] for r in csv.DictReader(f)] == ["timeout"]
    longer = _pipeline(tmp_path, extra="\n[batch]\nsession_timeout_s = 0\n")
    third = run_batch([lab], longer, out, scheduler=scheduler, progress=False)
    assert third.sessions[0].status == "done", third.sessions[0].error  # a new timeout


def test_batch_without_p_runs_the_bundled_pipeline_and_no_surface_is_a_result(
    robot, scheduler, tmp_path, runner
):
    # before: -p was required (usage error), and a session whose fit found no surface
    # looked like any other in the summary
    from tests.report.synth import write_synthetic

    lab = tmp_path / "lab"
    lab.mkdir()
    write_synthetic(lab / "short.txt", robot, "plane", duration=2.6)  # no surface
    os.mkfifo(lab / "pipe.txt")
    out = tmp_path / "out"
    res = runner.invoke(main, ["batch", str(lab), "-o", str(out), "--scheduler", scheduler,
                               "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "no -p given: running the bundled default pipeline lab_session" in res.stderr
    assert "pipe.txt: skipped: a named pipe (FIFO), not a regular file" in res.stderr
    assert "1 with no surface identified" in res.stderr
    assert "no surface: short.txt" in res.stderr
    df = pd.read_csv(out / "summary.csv")
    assert list(df["status"]) == ["no surface"] and list(df["surface"]) == [-1]
    html = (out / "index.html").read_text()
    assert "1 with no surface identified" in html and "pipe.txt: skipped" in html
    [folder] = (out / "sessions").iterdir()
    assert (folder / "report.html").is_file()  # the diagnostic report


def test_bundled_default_pipeline_is_pipelines_lab_session(repo_dir):
    bundled = default_pipeline_path()
    visible = repo_dir / "pipelines" / "lab_session.toml"
    assert bundled.read_bytes() == visible.read_bytes()
    assert load_pipeline(bundled).sha256 == load_pipeline(visible).sha256


@pytest.mark.parametrize("value", ["-1", "'soon'", "true", "nan"])
def test_session_timeout_key_is_validated(value, tmp_path):
    p = tmp_path / "p.toml"
    p.write_text(f"[batch]\nsession_timeout_s = {value}\n")
    with pytest.raises(PipelineError, match=r"p.toml: batch.session_timeout_s: expected a "
                       r"number of seconds >= 0 \(0: no limit\)"):
        load_pipeline(p)
    p.write_text("")
    assert load_pipeline(p).batch.session_timeout_s == 1800.0
