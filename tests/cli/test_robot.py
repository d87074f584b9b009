"""``surfid robot`` commands and the CLI's start-up behaviour."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from numpy.testing import assert_allclose

from surfid.cli import main


def test_fk_sensor_json_spec_acceptance(runner):
    # issue acceptance: position (0.850, 0.100, 1.585) m with z axis along base +y
    res = runner.invoke(main, ["robot", "fk", "--robot", "irb2000", "--joints", "0,0,0,90,90,0",
                               "--deg", "--frame", "sensor", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.output)
    assert_allclose(d["position_m"], [0.850, 0.100, 1.585], atol=1e-9)
    assert_allclose(np.array(d["rotation"])[:, 2], [0, 1, 0], atol=1e-9)
    # quaternion consistent with the matrix: rotating z by q gives +y
    x, y, z, w = d["quaternion_xyzw"]
    zr = [2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)]
    assert_allclose(zr, [0, 1, 0], atol=1e-9)


def test_fk_motor_human_output_in_mm(runner):
    res = runner.invoke(main, ["robot", "fk", "--joints", "0,0,0,141.3717,125.6637,-125.6637",
                               "--motor", "--frame", "sensor"])
    assert res.exit_code == 0, res.output
    assert "position [mm]: 850.000, 100.000, 1585.000" in res.output


def test_ik_round_trip_via_cli(runner):
    res = runner.invoke(main, ["robot", "fk", "--joints", "10,5,-5,30,60,20", "--deg", "--json"])
    d = json.loads(res.output)
    rot = ",".join(str(v) for row in d["rotation"] for v in row)
    pos = ",".join(str(v) for v in d["position_m"])
    res = runner.invoke(main, ["robot", "ik", "--si", "--position", pos, "--rotation", rot,
                               "--seed", "10,5,-5,30,60,20", "--json"])
    assert res.exit_code == 0, res.output
    assert_allclose(np.degrees(json.loads(res.output)["joints_rad"]), [10, 5, -5, 30, 60, 20],
                    atol=1e-6)


def test_ik_unreachable_exit_status(runner):
    res = runner.invoke(main, ["robot", "ik", "--position", "4000,0,0", "--quaternion", "0,0,0,1"])
    assert res.exit_code == 1
    assert "outside the workspace of irb2000" in res.output
    assert "Traceback" not in res.output


def test_bad_option_values(runner):
    res = runner.invoke(main, ["robot", "fk", "--joints", "1,2,3"])
    assert res.exit_code == 2
    assert "expected 6 comma-separated numbers, got 3" in res.output
    res = runner.invoke(main, ["robot", "fk", "--joints", "0,0,0,0,0,0", "--robot", "nope.toml"])
    assert res.exit_code == 1
    assert "nope.toml: no such file" in res.output


def test_show_flags_placeholders(runner):
    res = runner.invoke(main, ["robot", "show"])
    assert res.exit_code == 0, res.output
    assert "free length 230.000 mm   <-- PLACEHOLDER" in res.output
    assert "spring constant 0.3500 N/mm\n" in res.output  # thesis value: not a placeholder
    res = runner.invoke(main, ["robot", "show", "--json"])
    assert "tool.tip_radius_mm" in json.loads(res.output)["placeholders"]


def test_version(runner):
    from surfid import __version__

    res = runner.invoke(main, ["--version"])
    assert res.exit_code == 0 and __version__ in res.output


def test_help_imports_nothing_heavy():
    code = (
        "import sys\n"
        "from surfid.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = [m for m in ('numpy', 'scipy', 'pandas', 'open3d', 'trimesh', 'dask', "
        "'matplotlib', 'mcap') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "HEAVY []" in out.stdout
    assert "robot" in out.stdout


def test_python_dash_m():
    out = subprocess.run([sys.executable, "-m", "surfid", "--version"], capture_output=True,
                         text=True, check=True)
    assert out.stdout.startswith("surfid")
