"""The local example of ``docs/batch.md`` runs as documented."""

from __future__ import annotations

import re
import subprocess
import sys

from .conftest import REPO


def _example() -> str:
    text = (REPO / "docs" / "batch.md").read_text()
    section = text.split("## A tested example", 1)[1].split("\n## ", 1)[0]
    return re.search(r"```bash\n(.+?)\n```", section, flags=re.S).group(1)


def test_docs_example_runs(tmp_path):
    script = _example()
    script = script.replace("S=.venv/bin/surfid", f"S='{sys.executable} -m surfid'")
    script = script.replace("pipelines/", f"{REPO}/pipelines/")
    script = "set -eu\n" + script
    proc = subprocess.run(
        ["bash", "-c", script],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout + proc.stderr
    assert "exit status 3" in out and "again: 3" in out
    assert "2 sessions: 1 done, 0 skipped (up to date), 1 failed" in out
    assert "2 sessions: 0 done, 1 skipped (up to date), 1 failed" in out
    assert "failed: 2000-10-04/broken.txt: " in out and "not a recognised log" in out
    lab = tmp_path / "out" / "lab"
    [session] = (lab / "sessions").iterdir()
    assert (session / "report.html").is_file() and (session / "scene.mcap").is_file()
    html = (lab / "index.html").read_text()
    assert f'href="sessions/{session.name}/report.html"' in html
    assert (lab / "summary.parquet").is_file() and (
        lab / "workcell" / "cell.toml"
    ).is_file()
