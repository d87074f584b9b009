"""``surfid ingest`` and ``surfid info``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from surfid.cli import main

COLUMNS = (
    "t qr1 qr2 qr3 qr4 qr5 qr6 q1 q2 q3 q4 q5 q6 tau1 tau2 tau3 tau4 tau5 tau6 "
    "qd1 qd2 qd3 qd4 qd5 qd6 fx fy fz mx my mz"
)


def exc_text(robot, n=40, *, t0=0.0, runs=1, nan_row=None) -> str:
    """An Exc_handler log (lab-logs.md section 1), written without surfid.io."""
    from surfid.robot import motors_from_joints

    lines = [
        "% Exc_handler log",
        "% robot: irb2000",
        "% h: 0.005",
        "% started: 2000-10-03T10:15:00",
        f"% columns: {COLUMNS}",
    ]
    for _ in range(runs):
        t = t0 + np.arange(n) * 0.005
        q = np.radians([0, 0, 0, 90, 90, 0]) + np.linspace(0, 0.05, n)[:, None]
        m = motors_from_joints(robot, q)
        f = np.tile([0.1, 0.2, -4.0, 0.01, 0.02, 0.0], (n, 1))
        rows = np.column_stack([t, m, m, np.zeros((n, 6)), np.zeros((n, 6)), f])
        if nan_row is not None:
            rows[nan_row, 27] = np.nan
        lines += [" ".join(f"{v:.9g}" for v in r) for r in rows]
    return "\n".join(lines) + "\n"


@pytest.fixture
def logs(tmp_path, robot):
    a = tmp_path / "in" / "run_a.txt"
    a.parent.mkdir()
    a.write_text(exc_text(robot, nan_row=3))
    b = tmp_path / "in" / "run_b.log"
    b.write_text(exc_text(robot, n=25))
    runs = tmp_path / "in" / "two_runs.txt"
    runs.write_text(exc_text(robot, n=20, runs=2))
    bad = tmp_path / "in" / "garbage.dat"
    bad.write_bytes(b"\x00\x9f\x12binary" * 40)
    return {"a": a, "b": b, "runs": runs, "bad": bad}


def test_importing_the_command_module_does_not_import_numpy():
    code = "import sys, surfid.cli.ingest; sys.exit('numpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_ingest_one_log_into_one_session(runner, logs, tmp_path, robot):
    from surfid.io import read_log
    from surfid.io.session_file import read_session

    out = tmp_path / "out" / "a.mcap"
    res = runner.invoke(main, ["ingest", str(logs["a"]), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert f"-> {out}: 40 samples" in res.output and "1 invalid" in res.output
    back, meta = read_session(out)
    [direct] = read_log(logs["a"], robot)
    assert_allclose(back.t, direct.t, atol=1e-9)
    assert_array_equal(back.q, direct.q)
    assert_array_equal(back.wrench, direct.wrench)
    assert_array_equal(back.valid, direct.valid)
    assert back.notes == direct.notes and back.source_sha256 == direct.source_sha256
    assert meta.reader_options["time_repair"] == "error"
    assert sorted(p.name for p in out.parent.iterdir()) == ["a.mcap"]  # no temporaries


def test_ingest_several_logs_into_a_directory(runner, logs, tmp_path):
    out = tmp_path / "sessions"
    res = runner.invoke(
        main, ["ingest", str(logs["a"]), str(logs["b"]), "-o", str(out)]
    )
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.iterdir()) == ["run_a.mcap", "run_b.mcap"]


def test_concatenated_runs_need_split_runs(runner, logs, tmp_path):
    out = tmp_path / "r.mcap"
    res = runner.invoke(main, ["ingest", str(logs["runs"]), "-o", str(out)])
    assert res.exit_code == 1
    assert "two_runs.txt" in res.output and "--split-runs" in res.output
    assert not out.exists()
    res = runner.invoke(
        main, ["ingest", str(logs["runs"]), "-o", str(out), "--split-runs"]
    )
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.glob("r*.mcap")) == [
        "r_run1.mcap",
        "r_run2.mcap",
    ]
    res = runner.invoke(
        main,
        [
            "ingest",
            str(logs["runs"]),
            str(logs["b"]),
            "-o",
            str(tmp_path / "d"),
            "--split-runs",
        ],
    )
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == [
        "run_b.mcap",
        "two_runs_run1.mcap",
        "two_runs_run2.mcap",
    ]


def test_outputs_are_not_overwritten_without_the_flag(runner, logs, tmp_path):
    out = tmp_path / "a.mcap"
    out.write_bytes(b"precious")
    res = runner.invoke(main, ["ingest", str(logs["a"]), "-o", str(out)])
    assert res.exit_code == 1
    assert f"{out}: exists; pass --overwrite" in res.output
    assert out.read_bytes() == b"precious"
    res = runner.invoke(main, ["ingest", str(logs["a"]), "-o", str(out), "--overwrite"])
    assert res.exit_code == 0, res.output
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_a_failing_input_writes_nothing(runner, logs, tmp_path):
    out = tmp_path / "new" / "dir"
    res = runner.invoke(
        main, ["ingest", str(logs["a"]), str(logs["bad"]), "-o", str(out)]
    )
    assert res.exit_code == 1
    lines = [x for x in res.output.splitlines() if x.strip()]
    assert (
        len(lines) == 1 and "garbage.dat" in lines[0] and "Traceback" not in res.output
    )
    assert not (tmp_path / "new").exists()


def test_two_inputs_with_the_same_name_are_refused(runner, logs, tmp_path, robot):
    other = tmp_path / "elsewhere" / "run_a.txt"
    other.parent.mkdir()
    other.write_text(exc_text(robot, n=10))
    out = tmp_path / "both"
    res = runner.invoke(main, ["ingest", str(logs["a"]), str(other), "-o", str(out)])
    assert res.exit_code == 1
    assert "would also be written for" in res.output and "run_a.txt" in res.output
    assert not out.exists()


def test_bad_option_values(runner, logs, tmp_path):
    res = runner.invoke(
        main,
        ["ingest", str(logs["a"]), "--format", "nope", "-o", str(tmp_path / "x.mcap")],
    )
    assert res.exit_code == 2 and "expected one of" in res.output
    res = runner.invoke(main, ["ingest", str(logs["a"]), "-o", str(tmp_path / "x.txt")])
    assert res.exit_code == 2 and "expected a .mcap file name" in res.output
    res = runner.invoke(
        main,
        [
            "ingest",
            str(logs["a"]),
            "--time-repair",
            "guess",
            "-o",
            str(tmp_path / "x.mcap"),
        ],
    )
    assert res.exit_code == 2
    res = runner.invoke(
        main, ["ingest", str(tmp_path / "missing.txt"), "-o", str(tmp_path / "x.mcap")]
    )
    assert res.exit_code == 2 and "missing.txt" in res.output
    assert not list(tmp_path.glob("x.*"))


def test_ingest_a_ros2_bag_and_reingest_a_session(runner, tmp_path, logs):
    first = tmp_path / "a.mcap"
    assert (
        runner.invoke(main, ["ingest", str(logs["a"]), "-o", str(first)]).exit_code == 0
    )
    again = tmp_path / "again.mcap"
    res = runner.invoke(main, ["ingest", str(first), "-o", str(again)])
    assert res.exit_code == 0, res.output
    as_bag = tmp_path / "as_bag.mcap"
    res = runner.invoke(
        main, ["ingest", str(first), "--format", "mcap", "-o", str(as_bag)]
    )
    assert res.exit_code == 0, res.output
    from surfid.io.session_file import read_session

    a, _ = read_session(first)
    b, _ = read_session(again)
    c, _ = read_session(as_bag)
    assert_array_equal(a.q, b.q)
    assert_allclose(c.q, a.q, atol=0)
    assert c.format == "mcap" and a.format == "exc"


# ---------------------------------------------------------------------------
# info


def test_info_on_a_session_human_and_json(runner, logs, tmp_path):
    out = tmp_path / "a.mcap"
    assert (
        runner.invoke(main, ["ingest", str(logs["a"]), "-o", str(out)]).exit_code == 0
    )
    res = runner.invoke(main, ["info", str(out)])
    assert res.exit_code == 0, res.output
    for text in (
        "format session",
        "/joint_states 40",
        "rate      200 Hz",
        "invalid   1 samples",
        "joint_4",
        "90.000",
        "force [N]",
    ):
        assert text in res.output, text
    res = runner.invoke(main, ["info", str(out), "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report["format"] == "session"
    assert report["session"]["topics"]["/tf"] == 40
    [run] = report["runs"]
    assert run["samples"] == 40 and run["invalid_samples"] == 1
    assert run["sampling"]["rate"] == pytest.approx(200.0)
    assert run["joint_ranges"][3] == pytest.approx(
        [np.pi / 2, np.pi / 2 + 0.05]
    )  # SI: rad
    assert run["force_ranges"][2] == pytest.approx([-4.0, -4.0])


def test_info_on_a_lab_log_reports_gaps(runner, tmp_path, robot):
    text = exc_text(robot, n=30).splitlines()
    del text[15:18]  # three lost samples
    path = tmp_path / "gappy.txt"
    path.write_text("\n".join(text) + "\n")
    res = runner.invoke(main, ["info", str(path), "--json"])
    assert res.exit_code == 0, res.output
    [run] = json.loads(res.output)["runs"]
    assert run["gaps"]["count"] == 1 and run["gaps"]["lost_samples"] == 3
    res = runner.invoke(main, ["info", str(path)])
    assert "gaps      1 (about 3 lost samples" in res.output


def test_info_on_garbage_is_a_one_line_error(runner, logs):
    res = runner.invoke(main, ["info", str(logs["bad"])])
    assert res.exit_code == 1
    assert "garbage.dat" in res.output and "Traceback" not in res.output


def test_ingest_stores_gravity_compensated_contact_wrench(runner, tmp_path, repo_dir):
    # issue 4, item 5: the compensated wrench is its own topic next to the raw one.
    # The q5 sweep is free air: gravity compensation with the bundled payload
    # (7.0 kg, COG 139 mm on z_S) must leave only the sensor noise (~0.7 N).
    import numpy as np

    from surfid.io.session_file import read_session

    out = tmp_path / "sweep.mcap"
    res = runner.invoke(main, ["ingest", str(repo_dir / "sample_logs" / "q5_sweep.txt"),
                               "-o", str(out)])
    assert res.exit_code == 0, res.output
    log, meta = read_session(out)
    series = meta.extra_topics["/wrench_contact"]
    assert series.frame_id == "sensor"
    f_contact = np.asarray(series.wrench)[:, :3]
    f_raw = log.wrench[:, :3]
    # raw readings swing by up to m*g = 68.7 N over the sweep; compensated ones do not
    assert np.ptp(f_raw[:, 2]) > 50
    assert np.median(np.linalg.norm(f_contact, axis=1)) < 2.0
