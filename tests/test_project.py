"""The front door: README quick start, CI entry point and the top-level layout."""

from __future__ import annotations

import re


def _quick_start_commands(readme: str) -> list[str]:
    section = readme.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```bash\n(.+?)\n```", section, flags=re.S)


def test_readme_has_exactly_two_quick_start_commands(repo_dir):
    cmds = _quick_start_commands((repo_dir / "README.md").read_text())
    assert len(cmds) == 2
    assert all("\n" not in c for c in cmds)
    assert "surfid fit sample_logs/" in cmds[0]
    assert "pytest" in cmds[1]


def test_ci_runs_the_readme_test_command(repo_dir):
    test_cmd = _quick_start_commands((repo_dir / "README.md").read_text())[1]
    ci = (repo_dir / ".ci" / "run").read_text().splitlines()
    assert test_cmd in ci


def test_main_job_input_exists(repo_dir):
    main_cmd = _quick_start_commands((repo_dir / "README.md").read_text())[0]
    log = re.search(r"surfid fit (\S+)", main_cmd).group(1)
    assert (repo_dir / log).is_file()


def test_top_level_layout(repo_dir):
    for name in ("pyproject.toml", "surfid", "pipelines", "sample_logs", "tests", "docs",
                 "benchmarks", "README.md", ".ci/run"):
        assert (repo_dir / name).exists(), name


def test_readme_tour_commands_run(repo_dir, tmp_path):
    """Every command of the README's tour runs as written (from a folder laid out like
    the repository: sample_logs/ and pipelines/ beside out/), except the batch line,
    which tests/batch/test_docs.py runs in its documented form."""
    import shlex
    import subprocess
    import sys
    from pathlib import Path

    readme = (repo_dir / "README.md").read_text()
    block = re.search(r"## A tour\n+```bash\n(.+?)\n```", readme, flags=re.S).group(1)
    lines = [ln.split("  #", 1)[0].strip() for ln in block.splitlines()]
    cmds = [ln[len("$S "):] for ln in lines if ln.startswith("$S ")]
    assert len(cmds) >= 8 and any(c.startswith("batch ") for c in cmds)
    for name in ("sample_logs", "pipelines"):
        (tmp_path / name).symlink_to(repo_dir / name)
    exe = Path(sys.executable).with_name("surfid")
    for cmd in cmds:
        if cmd.startswith("batch "):
            continue
        proc = subprocess.run([str(exe), *shlex.split(cmd)], cwd=tmp_path, capture_output=True,
                              text=True, timeout=300)
        assert proc.returncode == 0, f"surfid {cmd}\n{proc.stdout}\n{proc.stderr}"
