"""Kill ``surfid batch`` (SIGKILL, whole process group) at random moments, then rerun.

The final outputs must be those of an uninterrupted run: the same files, byte
for byte (but for the clock readings ``surfid fit`` writes, see
``conftest.normalize``), and no temporary or half-written folder left behind.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

from .conftest import REPO, normalize, tree_bytes

N_KILLS = 3
SEED = 20001003


def _cmd(archive: Path, pipeline: Path, out: Path) -> list[str]:
    return [
        sys.executable,
        "-m",
        "surfid",
        "batch",
        str(archive),
        "-p",
        str(pipeline),
        "-o",
        str(out),
        "--jobs",
        "2",
        "--no-progress",
    ]


def _run_and_kill(archive, pipeline, out, delay: float) -> int | None:
    """Start a batch in its own process group; SIGKILL the group after ``delay`` s."""
    proc = subprocess.Popen(
        _cmd(archive, pipeline, out),
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        proc.wait(timeout=delay)
        return proc.returncode  # it finished first
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        return None
    finally:
        # no worker of the killed batch may survive and write on
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)


def _first_difference(want, got, differ) -> str:
    import difflib

    rel = sorted(differ, key=lambda r: (not r.endswith(".json"), r))[0]
    a = want[rel].decode("utf-8", "replace").splitlines()
    b = got[rel].decode("utf-8", "replace").splitlines()
    return f"{rel}:\n" + "\n".join(list(difflib.unified_diff(a, b, lineterm=""))[:40])


def test_killed_and_resumed_batch_equals_uninterrupted(
    archive, pipeline_file, first_run, tmp_path
):
    out = tmp_path / "killed"
    rng = random.Random(SEED)
    # from the start-up of the cluster (about 2 s) to the summary at the end of a run
    delays = [rng.uniform(0.2, 1.0) * (first_run.seconds + 2.0) for _ in range(N_KILLS)]
    for delay in sorted(delays):
        _run_and_kill(archive, pipeline_file, out, delay)
    proc = subprocess.run(
        _cmd(archive, pipeline_file, out), cwd=REPO, capture_output=True, timeout=300
    )
    assert proc.returncode == 3, proc.stderr  # the archive holds bad files

    want = tree_bytes(first_run.out, normalize)
    got = tree_bytes(out, normalize)
    assert sorted(got) == sorted(want)
    differ = [rel for rel in want if want[rel] != got[rel]]
    assert differ == [], _first_difference(want, got, differ)
    assert not [p for p in out.rglob("*") if p.name.startswith((".tmp-", ".trash-"))]
    assert not [p for p in (out / "sessions").iterdir() if p.name.startswith(".")]
