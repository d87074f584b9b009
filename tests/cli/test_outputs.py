"""Outputs of every command: inputs never destroyed, one-line path errors, nothing
partial, the no-surface exit status, the repair lines of ``surfid ingest``.

Each test here failed on the code before issue 13 (see the comments); the
immutable-folder test uses ``chattr +i`` (effective for root too) and a twin
monkeypatches the OS call, so both run everywhere.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess

import pytest

from surfid.cli import main
from tests.report.synth import synthetic_log, write_synthetic


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line_error(res, *needles):
    assert res.exit_code == 1, res.output
    assert isinstance(res.exception, SystemExit), repr(res.exception)  # no traceback
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def plane_txt(robot, tmp_path_factory):
    path = tmp_path_factory.mktemp("outputs") / "plane.txt"
    write_synthetic(path, robot, "plane", duration=6.0)
    return path


@pytest.fixture(scope="module")
def session_mcap(robot, tmp_path_factory):
    from surfid.io.session_file import write_session

    log, _ = synthetic_log(robot, "plane", duration=3.0)
    path = tmp_path_factory.mktemp("outputs") / "S.mcap"
    write_session(log, path, robot)
    return path


# ------------------------------------------------------------------ inputs are kept


def test_fit_refuses_an_output_folder_holding_the_input(plane_txt, tmp_path, runner):
    # before: `fit D/x -o D --overwrite` deleted D/x with the old D
    d = tmp_path / "D"
    d.mkdir()
    log = d / "x.txt"
    shutil.copy(plane_txt, log)
    digest = _sha(log)
    for out in (d, tmp_path / "E" / ".." / "D"):
        res = runner.invoke(main, ["fit", str(log), "-o", str(out), "--overwrite"])
        _one_line_error(res, "holds the input", "whatever --overwrite says")
        assert log.is_file() and _sha(log) == digest
    (tmp_path / "alias").symlink_to(d)  # through a symlinked folder
    res = runner.invoke(main, ["fit", str(log), "-o", str(tmp_path / "alias"), "--overwrite"])
    _one_line_error(res, "holds the input")
    # the input given as the output folder itself (a bag folder is an input)
    res = runner.invoke(main, ["fit", str(d), "-o", str(d), "--overwrite"])
    _one_line_error(res, "is the input")
    assert sorted(p.name for p in d.iterdir()) == ["x.txt"] and _sha(log) == digest


def test_fit_refuses_an_output_folder_holding_the_nominal_file(plane_txt, tmp_path, runner):
    out = tmp_path / "o"
    out.mkdir()
    nominal = out / "nominal.toml"
    nominal.write_text('[[surface]]\nkind = "plane"\nnormal = [0, 0, 1]\npoint_mm = [0, 0, 0]\n')
    res = runner.invoke(main, ["fit", str(plane_txt), "-o", str(out), "--overwrite",
                               "--nominal", str(nominal)])
    _one_line_error(res, "holds the input", "nominal.toml")
    assert nominal.is_file()


def test_ingest_refuses_to_overwrite_its_input(session_mcap, tmp_path, runner):
    # before: `ingest S.mcap -o S.mcap --overwrite` replaced the input
    src = tmp_path / "S.mcap"
    shutil.copy(session_mcap, src)
    digest = _sha(src)
    res = runner.invoke(main, ["ingest", str(src), "-o", str(src), "--overwrite"])
    _one_line_error(res, "is the input", "whatever --overwrite says")
    # a hard link to the input, and the input's folder with several inputs
    os_link = tmp_path / "hard.mcap"
    os_link.hardlink_to(src)
    res = runner.invoke(main, ["ingest", str(src), "-o", str(os_link), "--overwrite"])
    _one_line_error(res, "is the input")
    other = tmp_path / "T.mcap"
    shutil.copy(session_mcap, other)
    res = runner.invoke(main, ["ingest", str(src), str(other), "-o", str(tmp_path),
                               "--overwrite"])
    _one_line_error(res, "is the input")
    assert _sha(src) == digest and _sha(other) == digest
    assert sorted(p.name for p in tmp_path.iterdir()) == ["S.mcap", "T.mcap", "hard.mcap"]


def test_ingest_refuses_to_write_into_an_input_bag_folder(robot, tmp_path, runner):
    # before: the session was written into the rosbag2 folder (an input)
    from tests.io.test_ros2 import joints_and_wrench, write_bag

    (tj, q), (tw, w) = joints_and_wrench(n=30)
    bag = tmp_path / "rosbag2_2024"
    bag.mkdir()
    write_bag(bag / "rosbag2_2024_0.mcap", joints=(tj, q), wrenches=(tw, w))
    (bag / "metadata.yaml").write_text(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: mcap\n"
        "  relative_file_paths:\n    - rosbag2_2024_0.mcap\n")
    before = {p.name: _sha(p) for p in bag.iterdir()}
    res = runner.invoke(main, ["ingest", str(bag), "-o", str(bag / "session.mcap")])
    _one_line_error(res, "lies inside the input folder")
    assert {p.name: _sha(p) for p in bag.iterdir()} == before
    res = runner.invoke(main, ["ingest", str(bag), "-o", str(tmp_path / "s.mcap")])
    assert res.exit_code == 0, res.output


def test_calibrate_payload_refuses_to_overwrite_its_input(repo_dir, tmp_path, runner):
    # before: the payload TOML replaced the log
    log = tmp_path / "x.txt"
    shutil.copy(repo_dir / "sample_logs" / "q5_sweep.txt", log)
    digest = _sha(log)
    res = runner.invoke(main, ["calibrate", "payload", str(log), "-o", str(log), "--overwrite"])
    _one_line_error(res, "is the input")
    assert _sha(log) == digest


def test_calibrate_workcell_refuses_to_overwrite_its_input(plane_txt, tmp_path, runner):
    # before: cell.toml replaced the report it was made from
    res = runner.invoke(main, ["fit", str(plane_txt), "-o", str(tmp_path / "fit"),
                               "--kinds", "plane"])
    assert res.exit_code == 0, res.output
    report = tmp_path / "report.json"
    shutil.copy(tmp_path / "fit" / "report.json", report)
    digest = _sha(report)
    res = runner.invoke(main, ["calibrate", "workcell", str(report), "-o", str(report),
                               "--overwrite"])
    _one_line_error(res, "is the input")
    res = runner.invoke(main, ["calibrate", "workcell", str(report), "-o",
                               str(tmp_path / "c.toml"), "--rapid", str(report), "--overwrite"])
    _one_line_error(res, "is the input")
    assert _sha(report) == digest


def test_simulate_refuses_to_overwrite_its_scene(repo_dir, tmp_path, runner):
    # before: the log replaced the scene file it was simulated from
    scene = tmp_path / "scene.txt"
    shutil.copy(repo_dir / "surfid" / "sim" / "data" / "plane.toml", scene)
    digest = _sha(scene)
    res = runner.invoke(main, ["simulate", "--scene", str(scene), "--duration", "1",
                               "-o", str(scene), "--overwrite"])
    _one_line_error(res, "is the input")
    assert _sha(scene) == digest


# ------------------------------------------------------------- output path errors


def test_output_below_a_regular_file_is_one_line(plane_txt, tmp_path, runner):
    # before: FileExistsError (ingest) / NotADirectoryError traceback
    (tmp_path / "file.txt").write_text("x")
    bad = tmp_path / "file.txt" / "x.mcap"
    res = runner.invoke(main, ["ingest", str(plane_txt), "-o", str(bad)])
    _one_line_error(res, "file.txt/x.mcap: cannot create it", "is a file, not a folder")
    res = runner.invoke(main, ["fit", str(plane_txt), "-o", str(tmp_path / "file.txt" / "o")])
    _one_line_error(res, "is a file, not a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]


@pytest.mark.parametrize("command", ["ingest", "fit", "calibrate", "simulate"])
def test_output_name_of_300_characters_is_one_line(command, plane_txt, repo_dir, tmp_path,
                                                   runner):
    # before: OSError [Errno 36] File name too long, as a traceback (ingest, fit)
    name = "n" * 296 + (".mcap" if command == "ingest" else ".txt")
    out = str(tmp_path / name)
    args = {"ingest": ["ingest", str(plane_txt), "-o", out],
            "fit": ["fit", str(plane_txt), "-o", out],
            "calibrate": ["calibrate", "payload", str(repo_dir / "sample_logs" / "q5_sweep.txt"),
                          "-o", out],
            "simulate": ["simulate", "--scene", "plane", "--duration", "1", "-o", out]}[command]
    res = runner.invoke(main, args)
    _one_line_error(res, "bytes long; the file system allows 255")
    assert list(tmp_path.iterdir()) == []


def _chattr(flag: str, path) -> bool:
    try:
        proc = subprocess.run(["chattr", flag, str(path)], capture_output=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


def test_immutable_output_folder_is_one_line(repo_dir, tmp_path, runner):
    # before: PermissionError traceback from cli/calibrate.py write_atomic
    folder = tmp_path / "locked"
    folder.mkdir()
    if not _chattr("+i", folder):
        pytest.skip("chattr +i does not work here (the monkeypatched twin below runs)")
    try:
        res = runner.invoke(main, ["calibrate", "payload",
                                   str(repo_dir / "sample_logs" / "q5_sweep.txt"),
                                   "-o", str(folder / "payload.toml")])
        _one_line_error(res, "payload.toml: cannot write: operation not permitted")
    finally:
        _chattr("-i", folder)
    assert list(folder.iterdir()) == []


def test_unwritable_output_folder_is_one_line(repo_dir, tmp_path, runner, monkeypatch):
    # the same with the OS call failing as it does for a user without permission
    import os

    real_open = os.open

    def refuse(path, flags, *args, **kwargs):
        if flags & os.O_CREAT:
            raise PermissionError(13, "Permission denied", str(path))
        return real_open(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", refuse)
    res = runner.invoke(main, ["calibrate", "payload",
                               str(repo_dir / "sample_logs" / "q5_sweep.txt"),
                               "-o", str(tmp_path / "payload.toml")])
    _one_line_error(res, "payload.toml: cannot write: permission denied")
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ nothing partial


def test_failed_fit_leaves_no_created_parent_folders(robot, tmp_path, runner):
    # before: new/a/b was created before the log was analysed and left behind
    log = tmp_path / "air.txt"
    write_synthetic(log, robot, "plane", duration=4.0, force=0.3)  # no contact
    res = runner.invoke(main, ["fit", str(log), "-o", str(tmp_path / "new" / "a" / "b" / "o")])
    _one_line_error(res, "no contact found")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["air.txt"]


def test_interrupted_outputs_leave_nothing(plane_txt, tmp_path, runner, monkeypatch):
    # Ctrl-C while the outputs are written: no temporary folder, no created parents
    import surfid.pipeline

    def interrupted(tmp, *args, **kwargs):
        (tmp / "half.glb").write_bytes(b"x")
        raise KeyboardInterrupt

    monkeypatch.setattr(surfid.pipeline, "_write_outputs", interrupted)
    res = runner.invoke(main, ["fit", str(plane_txt), "-o", str(tmp_path / "new" / "o"),
                               "--kinds", "plane"])
    assert res.exit_code != 0
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------- no surface


def test_no_surface_keeps_the_report_and_exits_3(robot, tmp_path, runner):
    # before: exit status 1, the same as an error that wrote nothing
    log = tmp_path / "short.txt"
    write_synthetic(log, robot, "plane", duration=2.6)  # too few contact points
    out = tmp_path / "o"
    res = runner.invoke(main, ["fit", str(log), "-o", str(out), "--kinds", "plane"])
    assert res.exit_code == 3, res.output
    assert "short.txt: no surface identified; the diagnostic report is in" in res.stderr
    assert "0 surface(s)" in res.stdout
    report = json.loads((out / "report.json").read_text())
    assert report["surfaces"] == []
    assert any("no surface identified" in w["message"] for w in report["warnings"])
    assert (out / "report.html").is_file()


# ------------------------------------------------------------ what ingest prints


def test_ingest_prints_each_repair_line_unless_quiet(plane_txt, tmp_path, runner):
    # before: only "... N notes (k warnings/repairs)"; -q did not exist (usage error)
    src = plane_txt.read_text().splitlines(keepends=True)
    data = [i for i, ln in enumerate(src) if ln.strip() and not ln.startswith("%")]
    bad = [data[len(data) // 3], data[2 * len(data) // 3]]
    for i in bad:
        src[i] = " ".join(src[i].split()[:-1]) + "\n"
    log = tmp_path / "bad.txt"
    log.write_text("".join(src))
    res = runner.invoke(main, ["ingest", str(log), "-o", str(tmp_path / "a.mcap"),
                               "--skip-bad-lines"])
    assert res.exit_code == 0, res.output
    # every note of the reader, one line each, as `surfid info` lists them
    lines = res.stderr.splitlines()
    [skip] = [ln for ln in lines if ln.startswith("  skip: ")]
    assert f"bad.txt: skipped 2 bad data line(s) (skip_bad_lines) at line(s) {bad[0] + 1}, " \
        f"{bad[1] + 1}" in skip
    assert any(ln.startswith("  gap: ") for ln in lines), res.stderr
    assert "-> " in res.stdout and "2 warnings/repairs" in res.stdout
    quiet = runner.invoke(main, ["ingest", str(log), "-o", str(tmp_path / "b.mcap"),
                                 "--skip-bad-lines", "-q"])
    assert quiet.exit_code == 0 and quiet.stderr == "", quiet.stderr
    assert "-> " in quiet.stdout
    root_quiet = runner.invoke(main, ["-q", "ingest", str(log), "-o", str(tmp_path / "c.mcap"),
                                      "--skip-bad-lines"])
    assert root_quiet.exit_code == 0 and root_quiet.stderr == ""


def test_interrupted_ingest_leaves_nothing(plane_txt, tmp_path, runner, monkeypatch):
    # Ctrl-C while the second of two sessions is written: no session, no temporary
    # file, and the output folder it created is gone
    import surfid.io.session_file

    real = surfid.io.session_file.write_session
    calls = []

    def second_interrupted(log, path, *args, **kwargs):
        calls.append(path)
        if len(calls) == 2:
            path.write_bytes(b"half")
            raise KeyboardInterrupt
        return real(log, path, *args, **kwargs)

    monkeypatch.setattr(surfid.io.session_file, "write_session", second_interrupted)
    src = tmp_path / "in"
    src.mkdir()
    for name in ("a.txt", "b.txt"):
        shutil.copy(plane_txt, src / name)
    res = runner.invoke(main, ["ingest", str(src / "a.txt"), str(src / "b.txt"),
                               "-o", str(tmp_path / "new" / "sessions")])
    assert res.exit_code != 0 and len(calls) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]
