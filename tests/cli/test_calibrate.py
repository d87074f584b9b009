"""``surfid calibrate payload`` end to end on Exc_handler text logs written here by hand."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from surfid.cli import main
from tests.robot.reference import irb2000_sensor

D = math.pi / 180
MASS, COG, G = 7.0, np.array([0.0, 0.0, 0.139]), 9.81  # lab-setup.md
GEAR = np.array([120.0, 150.0, 110.0, 90.0, 80.0, 60.0])  # bundled default gear ratios
FS = 200.0


def _weight(q):
    r = irb2000_sensor(q)[:3, :3]
    f = MASS * r.T @ np.array([0.0, 0.0, -G])
    m = np.array([COG[1] * f[2] - COG[2] * f[1], COG[2] * f[0] - COG[0] * f[2],
                  COG[0] * f[1] - COG[1] * f[0]])
    return np.r_[f, m]


def write_exc_log(path, poses, rng, hold=1.5, move=0.8):
    """An Exc_handler text log (lab-logs.md, section 1): motor radians, raw N and N·dm."""
    parts, prev = [], None
    for p in np.asarray(poses, float):
        if prev is not None:
            s = 0.5 - 0.5 * np.cos(np.pi * np.arange(int(move * FS)) / (move * FS))
            parts.append(prev + s[:, None] * (p - prev))
        parts.append(np.tile(p, (int(hold * FS), 1)))
        prev = p
    q = np.concatenate(parts)
    t = np.arange(len(q)) / FS
    cache = {}
    w = np.array([cache.setdefault(qi.tobytes(), _weight(qi)) for qi in q])
    w -= _weight(np.array([0, 0, 0, 0, 90 * D, 0]))  # zeroed at the reset pose
    w += rng.normal(size=w.shape) * np.r_[[0.5] * 3, [0.02] * 3]
    motor = q * GEAR
    motor[:, 5] = GEAR[5] * q[:, 5] - motor[:, 4]  # q6 = (m6 + m5) / N6
    raw = w * np.array([1, -1, 1, 10, -10, 10])  # left-handed axes, N·m -> N·dm
    header = ("% Exc_handler log\n% robot: irb2000\n% h: 0.005\n"
              "% columns: t q1 q2 q3 q4 q5 q6 fx fy fz mx my mz\n")
    with open(path, "w") as fh:
        fh.write(header)
        np.savetxt(fh, np.c_[t, motor, raw], fmt="%.6f")
    return path


@pytest.fixture(scope="module")
def sweep_log(tmp_path_factory):
    poses = np.zeros((19, 6))
    poses[:, 4] = np.arange(-90, 91, 10) * D  # the thesis' q5 sweep
    return write_exc_log(tmp_path_factory.mktemp("logs") / "q5_sweep.txt", poses,
                         np.random.default_rng(7))


@pytest.fixture(scope="module")
def yaw_log(tmp_path_factory):
    poses = np.zeros((8, 6))
    poses[:, 4] = 90 * D
    poses[:, 5] = np.arange(-180, 180, 45) * D  # wrist yaw alone, tool vertical
    return write_exc_log(tmp_path_factory.mktemp("logs") / "yaw.txt", poses,
                         np.random.default_rng(8))


def test_payload_human_report(runner, sweep_log):
    res = runner.invoke(main, ["calibrate", "payload", str(sweep_log)])
    assert res.exit_code == 0, res.output
    out = res.output
    assert "payload from" in out and "q5_sweep.txt" in out
    assert "least squares (1 sigma)" in out and "thesis eqs. 5-6" in out
    mass_line = next(line for line in out.splitlines() if line.startswith("mass [kg]"))
    value, std = (float(x) for x in mass_line.split()[2:5:2])
    assert abs(value - MASS) < 0.01 * MASS and 0 < std < 0.05
    cog_z = next(line for line in out.splitlines() if line.startswith("cog z [mm]"))
    assert abs(float(cog_z.split()[3]) - 139.0) < 2.0
    assert "rank 10/10" in out
    assert "residual RMS vs sensor noise" in out
    assert "unobservable: none" in out
    assert "time ranges:" in out


def test_payload_json_is_si(runner, sweep_log):
    res = runner.invoke(main, ["calibrate", "payload", str(sweep_log), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    fit = d["fit"]
    assert abs(fit["mass_kg"] - MASS) < 0.01 * MASS
    assert np.all(np.abs(np.array(fit["cog_m"]) - COG) < 2e-3)  # metres
    assert fit["rank"] == 10 and fit["unobservable"] == []
    assert d["thesis"]["mass_kg"] == pytest.approx(MASS, rel=0.01)
    assert d["selection"]["n_selected"] > 1000
    assert d["robot"] == "irb2000" and d["output"] is None
    assert d["mount"] is None


def test_output_toml_written_atomically_and_not_overwritten(runner, sweep_log, tmp_path):
    out = tmp_path / "payload.toml"
    res = runner.invoke(main, ["calibrate", "payload", str(sweep_log), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert f"wrote {out}" in res.output
    section = tomllib.loads(out.read_text())["payload"]
    assert section["mass_kg"] == pytest.approx(MASS, rel=0.01)
    assert section["cog_mm"][2] == pytest.approx(139.0, abs=2.0)
    assert [p.name for p in tmp_path.iterdir()] == ["payload.toml"]  # no temp file left
    res = runner.invoke(main, ["calibrate", "payload", str(sweep_log), "-o", str(out)])
    assert res.exit_code == 1
    assert "exists (use --overwrite" in res.output
    res = runner.invoke(main, ["calibrate", "payload", str(sweep_log), "-o", str(out),
                               "--overwrite"])
    assert res.exit_code == 0, res.output


def test_degenerate_poses_are_reported_not_printed(runner, yaw_log, tmp_path):
    out = tmp_path / "payload.toml"
    res = runner.invoke(main, ["calibrate", "payload", str(yaw_log), "-o", str(out)])
    assert res.exit_code == 1
    text = res.output
    mass_line = next(line for line in text.splitlines() if line.startswith("mass [kg]"))
    assert mass_line.split()[2] == "unobservable"
    assert "unobservable (not printed): mass, cog_x, cog_y, cog_z" in text
    assert "gravity had a single direction in S" in text
    assert "payload not determined by these poses" in text
    assert not out.exists()


def test_mount_on_a_q5_sweep_is_refused_with_the_reason(runner, sweep_log):
    res = runner.invoke(main, ["calibrate", "payload", str(sweep_log), "--mount"])
    assert res.exit_code == 0, res.output
    assert "sensor mount: not determined" in res.output
    assert "plane through the origin" in res.output


def test_bad_options_and_missing_file(runner, sweep_log, tmp_path):
    res = runner.invoke(main, ["calibrate", "payload", str(sweep_log), "--max-speed", "0"])
    assert res.exit_code == 2
    assert "expected a positive speed" in res.output
    res = runner.invoke(main, ["calibrate", "payload", str(tmp_path / "nope.txt")])
    assert res.exit_code == 2
    res = runner.invoke(main, ["calibrate", "payload", str(sweep_log), "--robot", "nosuch"])
    assert res.exit_code == 1
    assert "not a bundled robot" in res.output


def test_group_imports_no_numpy_and_lists_its_commands(runner):
    code = ("import sys; import surfid.cli.calibrate as c; "
            "print('numpy' in sys.modules, sorted(c.calibrate.commands))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False ['payload']"
    res = runner.invoke(main, ["calibrate", "--help"])
    assert res.exit_code == 0, res.output
    assert "payload" in res.output
    from surfid.cli.calibrate import SUBCOMMANDS, _found

    for name, (mod, _) in SUBCOMMANDS.items():  # e.g. workcell, once its module exists
        assert (name in res.output) == _found(mod)
