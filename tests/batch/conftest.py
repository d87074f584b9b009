"""Fixtures of the batch tests: a real Dask LocalCluster, an archive of sessions, a run.

The archive holds short simulated sessions (``surfid simulate``) in the three
lab formats, one per surface kind, plus one bad file per failure mode: binary
garbage, a MAT file cut short and a file in a format the pipeline does not
accept. ``first_run`` processes it once with the real ``lab_session``
pipeline on the cluster; several tests inspect that output (copies of it).
"""

from __future__ import annotations

import logging
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PIPELINE = REPO / "pipelines" / "lab_session.toml"

# (relative path, scene, format, seed, duration [s]): shortest durations with contact
SESSIONS = (
    ("2000-10-03/plane.txt", "plane", "exc", 1, 20.0),
    ("2000-10-04/cylinder.mat", "cylinder", "mat", 2, 30.0),
    ("2000-10-05/sphere.plog", "sphere", "plog", 3, 40.0),
)
BAD = ("2000-10-04/garbage.txt", "2000-10-05/truncated.mat", "2000-10-05/notes.dat")


def simulate_cmd(
    path: Path, scene: str, fmt: str, seed: int, duration: float
) -> list[str]:
    return [
        sys.executable,
        "-m",
        "surfid",
        "simulate",
        "--scene",
        scene,
        "--duration",
        str(duration),
        "--seed",
        str(seed),
        "--format",
        fmt,
        "-o",
        str(path),
    ]


def make_archive(root: Path) -> Path:
    """The test archive below ``root``: good sessions (made in parallel), bad files."""
    procs = []
    for rel, scene, fmt, seed, duration in SESSIONS:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        procs.append(
            subprocess.Popen(
                simulate_cmd(root / rel, scene, fmt, seed, duration),
                cwd=REPO,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
            )
        )
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err.decode()
    (root / BAD[0]).write_bytes(bytes(range(256)) * 8)
    mat = (root / SESSIONS[1][0]).read_bytes()
    (root / BAD[1]).write_bytes(mat[: len(mat) // 3])
    # selected by the pipeline (*.dat) but a surfid session file, not a lab log
    from surfid.io import read_log
    from surfid.io.session_file import write_session
    from surfid.robot import load_robot

    robot = load_robot("irb2000")
    [log] = read_log(root / SESSIONS[0][0], robot)
    write_session(log, root / BAD[2], robot)
    (root / "README.md").write_text("not selected by the pipeline\n")
    return root


@pytest.fixture(scope="session")
def archive(tmp_path_factory) -> Path:
    """A folder of simulated sessions with bad files among them (made once)."""
    return make_archive(tmp_path_factory.mktemp("archive"))


@pytest.fixture(scope="session")
def pipeline_file(tmp_path_factory) -> Path:
    """``pipelines/lab_session.toml`` without meshes, scene.mcap, report.html (speed).

    The documented example in ``test_docs.py`` runs the file as it is.
    """
    text = PIPELINE.read_text()
    assert text.count("\nseed = 0\n") == 1
    text = text.replace(
        "\nseed = 0\n",
        "\nseed = 0\nwrite_mesh = false\nwrite_mcap = false\nwrite_html = false\n",
    )
    path = tmp_path_factory.mktemp("pipeline") / "lab_session.toml"
    path.write_text(text)
    return path


@pytest.fixture(scope="session")
def scheduler():
    """Address of a real Dask LocalCluster: 2 single-threaded workers, loopback."""
    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        cluster = LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.CRITICAL,
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


@dataclass(frozen=True)
class FirstRun:
    out: Path
    result: object
    seconds: float


@pytest.fixture(scope="session")
def first_run(archive, pipeline_file, scheduler, tmp_path_factory) -> FirstRun:
    """The archive processed once, uninterrupted, on the cluster (copy: do not edit)."""
    from surfid.batch import run_batch

    out = tmp_path_factory.mktemp("first") / "out"
    t0 = time.perf_counter()
    result = run_batch(
        [archive], pipeline_file, out, scheduler=scheduler, progress=False
    )
    return FirstRun(out=out, result=result, seconds=time.perf_counter() - t0)


def copy_tree(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


_CREATED_HTML = re.compile(rb"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(?:\.\d+)?(?:\+00:00|Z)?")


def normalize(rel: str, data: bytes) -> bytes:
    """Blank what ``surfid fit`` writes that depends on the clock.

    ``report.json`` has ``created_utc`` and ``timing_s``, ``report.html`` the
    creation time; ``manifest.json`` therefore lists other hashes for them.
    """
    import json

    name = rel.rsplit("/", 1)[-1]
    if name == "report.json":
        d = json.loads(data)
        d.pop("created_utc", None)
        d.pop("timing_s", None)
        return json.dumps(d, sort_keys=True).encode()
    if name == "report.html":
        return _CREATED_HTML.sub(b"<time>", data)
    if name == "manifest.json":
        d = json.loads(data)
        for f in ("report.json", "report.html"):
            d["outputs"].pop(f, None)
        return json.dumps(d, sort_keys=True).encode()
    return data


def tree_bytes(root: Path, normalize=None) -> dict[str, bytes]:
    """Every file below ``root`` (but the lock) by relative path, for comparisons."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and p.name != ".lock":
            rel = p.relative_to(root).as_posix()
            data = p.read_bytes()
            out[rel] = data if normalize is None else normalize(rel, data)
    return out
