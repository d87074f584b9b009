"""``surfid simulate`` and ``surfid simulate payload-sweep``."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from surfid.cli import main


def test_simulate_writes_log_and_truth(runner, robot, tmp_path):
    out = tmp_path / "plane.txt"
    res = runner.invoke(main, ["simulate", "--scene", "plane", "--duration", "2",
                               "--seed", "3", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "wrote" in res.output and out.exists()
    truth = json.loads((tmp_path / "plane.txt.truth.json").read_text())
    assert truth["seed"] == 3 and truth["scene"]["name"] == "plane"
    from surfid.io import read_log

    (log,) = read_log(out, robot)
    assert log.n == 401 and log.meta["scene"] == "plane"
    assert not list(tmp_path.glob(".*"))  # no temporary files left


def test_simulate_is_deterministic(runner, tmp_path):
    outs = []
    for name in ("a.plog", "b.plog"):
        out = tmp_path / name
        res = runner.invoke(main, ["simulate", "--scene", "multi", "--duration", "1",
                                   "--seed", "9", "-o", str(out)])
        assert res.exit_code == 0, res.output
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]
    # the 1 kHz force signal is in the Palsjo file
    text = outs[0].decode()
    assert text.count("\nforce ") == 1001 and text.count("\njoints ") == 201


def test_refuses_to_overwrite(runner, tmp_path):
    out = tmp_path / "x.mat"
    args = ["simulate", "--scene", "sphere", "--duration", "0.5", "-o", str(out)]
    assert runner.invoke(main, args).exit_code == 0
    res = runner.invoke(main, args)
    assert res.exit_code == 1 and "exists (use --overwrite" in res.output
    assert runner.invoke(main, [*args, "--overwrite"]).exit_code == 0


def test_speed_and_trajectory_options(runner, tmp_path):
    out = tmp_path / "c.txt"
    res = runner.invoke(main, ["simulate", "--scene", "cylinder", "--trajectory", "circle",
                               "--speed", "2", "--duration", "0.5", "--noise", "0",
                               "-o", str(out)])
    assert res.exit_code == 0, res.output
    truth = json.loads((tmp_path / "c.txt.truth.json").read_text())
    assert truth["info"]["trajectory"]["speed"] == 2.0
    assert truth["noise"]["force_sigma"] == 0.0


def test_waypoint_file_and_scene_file(runner, tmp_path):
    wp = tmp_path / "w.txt"
    wp.write_text("% kind: joints_deg\n0 0 0 0 90 90 0 0\n1 0 2 0 90 90 0 0\n")
    scene = tmp_path / "s.toml"
    scene.write_text("[[surface]]\nkind = 'plane'\npoint_mm = [0, 2000, 0]\n"
                     "normal = [0, -1, 0]\n")
    out = tmp_path / "w.mat"
    res = runner.invoke(main, ["simulate", "--scene", str(scene), "--trajectory", str(wp),
                               "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "1.00 s" in res.output


@pytest.mark.parametrize(("args", "message", "code"), [
    (["--scene", "plane"], "give --scene and -o", 2),
    (["--scene", "plane", "-o", "x.csv"], "cannot tell the format from 'x.csv'", 2),
    (["--scene", "nowhere", "-o", "x.txt"], "unknown scene 'nowhere'", 1),
    (["--scene", "plane", "--speed", "0", "-o", "x.txt"], "expected a positive factor", 2),
])
def test_bad_arguments(runner, tmp_path, args, message, code):
    res = runner.invoke(main, ["simulate", *args], catch_exceptions=False) if code == 2 else \
        runner.invoke(main, ["simulate", *args])
    assert res.exit_code == code
    assert message in res.output


def test_payload_sweep_command(runner, robot, tmp_path):
    out = tmp_path / "sweep.txt"
    res = runner.invoke(main, ["simulate", "payload-sweep", "--dwell", "0.3",
                               "--move-time", "0.5", "-o", str(out)])
    assert res.exit_code == 0, res.output
    from surfid.io import read_log

    (log,) = read_log(out, robot)
    q5 = np.degrees(log.q[:, 4])
    assert q5[0] == pytest.approx(-90.0, abs=1e-3) and q5[-1] == pytest.approx(90.0, abs=0.5)
    truth = json.loads((tmp_path / "sweep.txt.truth.json").read_text())
    assert truth["info"]["trajectory"]["kind"] == "payload_sweep"


def test_payload_sweep_too_fast(runner, tmp_path):
    res = runner.invoke(main, ["simulate", "payload-sweep", "--move-time", "0.2",
                               "-o", str(tmp_path / "s.txt")])
    assert res.exit_code == 2 and "too close to the 50 deg/s limit" in res.output


def test_help_lists_the_subcommand(runner):
    res = runner.invoke(main, ["simulate", "--help"])
    assert res.exit_code == 0 and "payload-sweep" in res.output


def test_import_is_light():
    code = ("import sys, surfid.cli.simulate; "
            "sys.exit(1 if 'numpy' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
