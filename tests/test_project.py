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
