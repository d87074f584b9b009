"""Benchmark of ``surfid batch``: throughput with 1 and 2 workers, and its overhead.

Simulated sessions (short, made once with ``surfid simulate`` into a cache
folder) are processed

1. in-process: :func:`surfid.pipeline.run_fit` in a loop (the work itself),
2. with ``surfid batch --jobs 1`` and ``--jobs 2`` into fresh output folders,
3. with ``surfid batch --jobs 2`` again into the same folder (everything is
   skipped: the cost of checking manifests).

It prints sessions/s, the speed-up of 2 workers over 1 (target >= 1.7x on
2 cores) and the per-session overhead of the batch machinery: ``--jobs 1``
wall time minus the in-process loop, divided by the sessions, in all and
without the fixed cost of a batch (a run on an empty folder: cluster start-up
and shut-down, summary); and, independent of the machine's load, the cost the
machinery adds to each session (``run_session`` against ``run_fit``,
interleaved in this process). The loop runs with single-threaded BLAS, as the
workers do. The speed-up needs an otherwise idle machine: the load average
before and after is printed.

Usage::

    .venv/bin/python benchmarks/bench_batch.py              # 200 sessions
    .venv/bin/python benchmarks/bench_batch.py --sessions 20
"""

from __future__ import annotations

import os

# the in-process loop runs single-threaded numerics, as every Dask worker does
# (its nanny sets these too): the comparison is one core against one core
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SCENES = ("plane", "cylinder", "sphere")


DURATIONS = {"plane": 20.0, "cylinder": 30.0, "sphere": 40.0}
"""Simulated seconds per scene: the shortest with a few seconds of contact."""


def _simulate(args: tuple[str, str, float, int, str]) -> None:
    """One ``surfid simulate`` call, in-process (in a worker process of the pool)."""
    import contextlib
    import io

    from surfid.cli import main

    scene, fmt, duration, seed, path = args
    with (
        contextlib.redirect_stdout(io.StringIO()),
        contextlib.redirect_stderr(io.StringIO()),
    ):
        main(
            [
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
                path,
            ],
            standalone_mode=False,
        )


def make_sessions(cache: Path, n: int, scale: float) -> list[Path]:
    """The first ``n`` simulated sessions in ``cache`` (made if missing, 2 at once)."""
    from concurrent.futures import ProcessPoolExecutor

    paths, todo = [], []
    for i in range(n):
        scene = SCENES[i % len(SCENES)]
        path = cache / f"day{i // 50:02d}" / f"{scene}_{i:04d}.txt"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".part.{path.name}")
            todo.append(
                ((scene, "exc", DURATIONS[scene] * scale, i, str(tmp)), tmp, path)
            )
        paths.append(path)
    if todo:
        print(
            f"simulating {len(todo)} sessions into {cache} (once) ...", file=sys.stderr
        )
        with ProcessPoolExecutor(max_workers=2) as pool:
            for (_, tmp, path), _ in zip(
                todo, pool.map(_simulate, [t[0] for t in todo]), strict=True
            ):
                os.replace(tmp, path)
                truth = tmp.with_name(tmp.name + ".truth.json")
                truth.unlink(missing_ok=True)
    return paths


def bench_in_process(paths: list[Path], work: Path, pipeline: Path) -> float:
    """Seconds for run_fit over every session, in this process."""
    from surfid.batch import load_pipeline
    from surfid.errors import SurfidError
    from surfid.pipeline import run_fit
    from surfid.robot import load_robot

    fit = load_pipeline(pipeline).fit
    robot = load_robot("irb2000")
    options = fit.options()
    t0 = time.perf_counter()
    for i, p in enumerate(paths):
        try:
            run_fit(
                p,
                work / f"s{i}",
                robot=robot,
                kinds=fit.kinds,
                seed=fit.seed,
                options=options,
            )
        except SurfidError:
            pass  # a session without contact fails in the batch too
    return time.perf_counter() - t0


def bench_machinery(
    folder: Path, out: Path, pipeline: Path, k: int
) -> tuple[float, float]:
    """Mean seconds per session of run_fit and of run_session, interleaved, in-process.

    The difference is what the batch machinery adds to each session outside Dask
    (hashing, manifest, atomic folder), independent of the load of the machine.
    """
    from surfid.batch import discover_sessions, load_pipeline, run_session
    from surfid.errors import SurfidError
    from surfid.pipeline import run_fit
    from surfid.robot import load_robot

    pipe = load_pipeline(pipeline)
    (out / "sessions").mkdir(parents=True)
    tasks = discover_sessions([folder], pipe, out)[: k + 1]
    robot = load_robot("irb2000")
    options = pipe.fit.options()
    run_session(tasks[0])  # warm up: imports, caches
    t_fit = t_session = 0.0
    for i, task in enumerate(tasks[1:]):
        t0 = time.perf_counter()
        with contextlib.suppress(SurfidError):
            run_fit(
                task.input_path,
                out / f"fit{i}",
                robot=robot,
                kinds=pipe.fit.kinds,
                seed=pipe.fit.seed,
                options=options,
            )
        t1 = time.perf_counter()
        run_session(task)
        t_session += time.perf_counter() - t1
        t_fit += t1 - t0
    n = max(len(tasks) - 1, 1)
    return t_fit / n, t_session / n


def bench_batch(
    folder: Path, pipeline: Path, out: Path, jobs: int
) -> tuple[float, int]:
    """Wall seconds and exit status of one ``surfid batch`` run."""
    cmd = [
        sys.executable,
        "-m",
        "surfid",
        "batch",
        str(folder),
        "-p",
        str(pipeline),
        "-o",
        str(out),
        "--jobs",
        str(jobs),
        "--no-progress",
    ]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode not in (0, 3):
        sys.exit(f"surfid batch failed ({proc.returncode}):\n{proc.stderr}")
    return seconds, proc.returncode


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--sessions", type=int, default=200, help="number of sessions [200]"
    )
    ap.add_argument(
        "--scale",
        type=float,
        default=1.25,
        help="factor on the simulated seconds per session "
        "(plane 20 s, cylinder 30 s, sphere 40 s) [1.25]",
    )
    cache_home = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    ap.add_argument(
        "--cache",
        type=Path,
        default=cache_home / "surfid" / "bench_batch",
        help="folder of the simulated sessions, made once "
        "[$XDG_CACHE_HOME/surfid/bench_batch]",
    )
    ap.add_argument(
        "--pipeline", type=Path, default=REPO / "pipelines" / "fit_only.toml"
    )
    args = ap.parse_args(argv)

    load_before = os.getloadavg()[0]
    cache = args.cache / f"x{args.scale:g}"
    paths = make_sessions(cache, args.sessions, args.scale)
    n = len(paths)
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as tmp:
        tmp = Path(tmp)
        # the batch must see exactly these sessions: a folder of links to the cache
        folder = tmp / "archive"
        for p in paths:
            link = folder / p.relative_to(cache)
            link.parent.mkdir(parents=True, exist_ok=True)
            os.symlink(p, link)
        (tmp / "empty").mkdir()
        t_empty, _ = bench_batch(tmp / "empty", args.pipeline, tmp / "out0", 1)
        t_loop = bench_in_process(paths, tmp / "inproc", args.pipeline)
        m_fit, m_session = bench_machinery(
            folder, tmp / "machinery", args.pipeline, min(n, 20)
        )
        t1, rc = bench_batch(folder, args.pipeline, tmp / "out1", 1)
        t2, _ = bench_batch(folder, args.pipeline, tmp / "out2", 2)
        t_skip, _ = bench_batch(folder, args.pipeline, tmp / "out2", 2)
        failed = ""
        if rc == 3:
            failed = sum(1 for _ in open(tmp / "out1" / "failures.csv")) - 1
            failed = f" ({failed} sessions failed, e.g. no contact)"
        shutil.rmtree(tmp / "inproc", ignore_errors=True)
    cores = (
        len(os.sched_getaffinity(0))
        if hasattr(os, "sched_getaffinity")
        else os.cpu_count()
    )
    print(
        f"load average (1 min): {load_before:.2f} before, {os.getloadavg()[0]:.2f} after"
    )
    print(
        f"surfid batch benchmark: {n} simulated sessions (plane/cylinder/sphere), "
        f"pipeline {args.pipeline.name}, {cores} cores{failed}"
    )
    print(f"  in-process run_fit loop : {t_loop:8.2f} s  {n / t_loop:7.2f} sessions/s")
    print(f"  surfid batch --jobs 1   : {t1:8.2f} s  {n / t1:7.2f} sessions/s")
    print(f"  surfid batch --jobs 2   : {t2:8.2f} s  {n / t2:7.2f} sessions/s")
    print(f"  speed-up 2 vs 1 workers : {t1 / t2:8.2f} x  (target >= 1.7 x on 2 cores)")
    print(
        f"  batch on an empty folder: {t_empty:8.2f} s  (start-up and shut-down of a "
        "1-worker cluster, summary)"
    )
    print(
        f"  batch overhead (jobs 1) : {(t1 - t_loop) / n * 1e3:8.1f} ms/session "
        f"(wall time over the loop; {(t1 - t_loop - t_empty) / n * 1e3:.1f} ms/session "
        "without the fixed start-up)"
    )
    print(
        f"  machinery per session   : {(m_session - m_fit) * 1e3:8.1f} ms/session "
        f"(run_session {m_session * 1e3:.0f} ms vs run_fit {m_fit * 1e3:.0f} ms, "
        f"in-process, interleaved, {min(n, 20)} sessions)"
    )
    print(
        f"  rerun, all up to date   : {t_skip:8.2f} s  "
        f"({t_skip / n * 1e3:.1f} ms/session)"
    )


if __name__ == "__main__":
    main()
