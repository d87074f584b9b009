"""Shared fixtures: the bundled robot, a seeded RNG, the CLI runner, the MCAP validator."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=200, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def robot():
    from surfid.robot import load_robot

    return load_robot("irb2000")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture
def runner():
    from click.testing import CliRunner

    return CliRunner()


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return REPO / "tests" / "data"


@pytest.fixture(scope="session")
def repo_dir() -> Path:
    return REPO


MCAPCHECK_SRC = Path(os.environ.get("MCAPCHECK_SRC",
                                    REPO.parent / "shared" / "tools" / "mcapcheck"))


def _go() -> str | None:
    found = shutil.which("go")
    if found:
        return found
    fallback = Path("/usr/local/go/bin/go")
    return str(fallback) if fallback.is_file() else None


@pytest.fixture(scope="session")
def mcapcheck(tmp_path_factory) -> Path:
    """The independent MCAP validator (Go, on Foxglove's go/mcap library).

    ``dev/setup --test`` builds it into ``.venv/bin``; otherwise it is built
    here from ``../shared/tools/mcapcheck`` (or ``$MCAPCHECK_SRC``). Without
    a Go toolchain or the sources the tests that need it are skipped with
    the reason, except under CI (``$CI`` set), where that is a failure.
    """
    built = REPO / ".venv" / "bin" / "mcapcheck"
    if built.is_file() and os.access(built, os.X_OK):
        return built
    go = _go()
    problem = None
    if go is None:
        problem = ("Go toolchain not found (neither `go` on PATH nor /usr/local/go/bin/go): "
                   "cannot build the mcapcheck validator")
    elif not (MCAPCHECK_SRC / "main.go").is_file():
        problem = f"mcapcheck sources not found at {MCAPCHECK_SRC}"
    if problem:
        if os.environ.get("CI"):
            pytest.fail(problem + " (CI must run the MCAP validator)")
        pytest.skip(problem)
    out = tmp_path_factory.mktemp("mcapcheck") / "mcapcheck"
    env = {**os.environ, "GOFLAGS": "-mod=mod"}
    env.setdefault("GOCACHE", str(Path.home() / ".cache" / "go-build"))
    proc = subprocess.run([go, "build", "-o", str(out), "."], cwd=MCAPCHECK_SRC, env=env,
                          capture_output=True, text=True, timeout=600, check=False)
    if proc.returncode != 0:
        pytest.fail(f"building mcapcheck failed:\n{proc.stdout}\n{proc.stderr}")
    return out
