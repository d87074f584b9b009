"""The default ``surfid fit`` path stays lean: no open3d, no matplotlib (issue 14, item 4).

Each check runs in a fresh interpreter, so modules other tests imported do not count.
``surfid --help`` must not even import numpy or pandas.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("open3d", "matplotlib")


def _run(code: str, *args: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          timeout=600, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


_FIT = """
import json, sys
from surfid.cli import main
main(["-q", "fit", sys.argv[1], "-o", sys.argv[2], "--no-progress"], standalone_mode=False)
print(json.dumps({"loaded": sorted(m for m in sys.modules if m.split(".")[0] in sys.argv[3:])}))
"""


@pytest.mark.slow
def test_fit_imports_neither_open3d_nor_matplotlib(tmp_path):
    out = tmp_path / "out"
    got = _run(_FIT, str(ROOT / "sample_logs" / "thesis_cylinder.txt"), str(out), *HEAVY)
    assert got["loaded"] == [], got
    # and it wrote everything it writes otherwise
    names = {p.name for p in out.iterdir()}
    assert {"report.html", "contacts.ply", "surfaces.glb", "surfaces.ply", "surfaces.stl",
            "scene.mcap", "cell.toml"} <= names


def test_the_check_sees_a_heavy_import():
    """Negative control: the same probe reports a module that was imported."""
    code = ("import json, sys, matplotlib\n"
            "print(json.dumps({'loaded': sorted(m for m in sys.modules "
            "if m.split('.')[0] in sys.argv[1:])}))")
    assert "matplotlib" in _run(code, *HEAVY)["loaded"]


def test_help_imports_neither_numpy_nor_pandas():
    code = """
import json, sys
from surfid.cli import main
try:
    main(["--help"], standalone_mode=False)
except SystemExit:
    pass
print(json.dumps({"loaded": sorted(m for m in sys.modules if m.split(".")[0] in sys.argv[1:])}))
"""
    got = _run(code, "numpy", "pandas", "scipy", *HEAVY)
    assert got["loaded"] == [], got
