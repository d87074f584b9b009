"""The batch engine: run one Dask task per session, gather, write the summaries.

:func:`run_batch` discovers the sessions
(:func:`~surfid.batch.session.discover_sessions`), creates a Dask client
(:func:`dask_client`: a new loopback :class:`~distributed.LocalCluster` or an
existing scheduler; the same code path afterwards), submits one task per
session (:func:`~surfid.batch.session.run_session`) and gathers them as they
complete (:func:`execute`), then writes the failure list, the work-cell step
and the summary. See ``docs/batch.md``.
"""

from __future__ import annotations

import contextlib
import functools
import os
import secrets
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from surfid.batch.failures import FAILURE_COLUMNS as FAILURE_COLUMNS
from surfid.batch.failures import _known_failures, _write_failure_logs
from surfid.batch.files import atomic_write_bytes, clean_stale, remove_dir
from surfid.batch.guard import TIMEOUT_EXIT_STATUS as TIMEOUT_EXIT_STATUS
from surfid.batch.guard import _crash_result, run_guarded
from surfid.batch.pipeline_file import Pipeline, load_pipeline
from surfid.batch.session import (
    SessionResult,
    SessionTask,
    Status,
    _load_robot,
    discover_sessions,
    is_batch_outdir,
    run_session,
)
from surfid.batch.summary import write_summary
from surfid.errors import PipelineError


@dataclass(frozen=True, slots=True, kw_only=True)
class BatchResult:
    """What :func:`run_batch` did.

    Attributes
    ----------
    outdir : str
    sessions : tuple of SessionResult
        Sorted by session id.
    seconds : float
        Wall time.
    """

    outdir: str
    sessions: tuple[SessionResult, ...]
    seconds: float
    notes: tuple[str, ...] = ()
    """What the discovery skipped, one line each (FIFOs and other non-regular files,
    the batch's own outputs, other batches' output folders)."""
    pipeline: str = ""
    """The pipeline file that ran."""

    def count(self, status: Status) -> int:
        """Number of sessions with ``status``."""
        return sum(s.status == status for s in self.sessions)

    def count_outcome(self, outcome: str) -> int:
        """Number of sessions with :attr:`SessionResult.outcome` ``outcome``."""
        return sum(s.outcome == outcome for s in self.sessions)

    @property
    def n_failed(self) -> int:
        """Number of failed sessions."""
        return self.count("failed")

    @property
    def ok(self) -> bool:
        """True if no session failed."""
        return self.n_failed == 0


@contextlib.contextmanager
def _lock(outdir: Path) -> Iterator[None]:
    """Exclusive lock on ``outdir`` (two batches must not write the same folder)."""
    import fcntl

    f = open(outdir / ".lock", "a+b")
    try:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            raise PipelineError(
                f"{outdir}: another surfid batch is writing this "
                "folder (locked); wait for it or choose another -o"
            ) from err
        yield
    finally:
        f.close()


@contextlib.contextmanager
def dask_client(
    jobs: int | None = None, scheduler: str | None = None, verbose: bool = False
) -> Iterator[Any]:
    """A Dask client: on ``scheduler`` if given, else on a new :class:`LocalCluster`.

    The local cluster has ``jobs`` single-threaded worker processes (default:
    one per usable core), listens on 127.0.0.1 only and has no dashboard. A
    task whose worker dies is retried once on another worker (it may only
    have been queued there, next to a file that crashes); a file that kills
    two workers is recorded as failed.
    """
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as err:
            raise PipelineError(
                f"cannot connect to the Dask scheduler at {scheduler}: {err}"
            ) from err
        try:
            yield client
        finally:
            client.close()
        return
    n = jobs or _cpu_count()
    with dask.config.set(
        {
            "distributed.scheduler.allowed-failures": 1,
            "distributed.scheduler.worker-saturation": 1.0,
        }
    ):
        cluster = LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=logging.WARNING if verbose else logging.CRITICAL,
            # no dashboard; the scheduler's small HTTP server (health checks) would
            # otherwise take the fixed port 8787: a free loopback port instead
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        )
        try:
            client = Client(cluster)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


def _cpu_count() -> int:
    if hasattr(os, "sched_getaffinity"):
        return max(len(os.sched_getaffinity(0)), 1)
    return os.cpu_count() or 1


class _Progress:
    """tqdm bar on stderr with done/failed/skipped counts."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.counts = {"done": 0, "failed": 0, "skipped": 0}
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(
                total=total,
                file=sys.stderr,
                unit="session",
                dynamic_ncols=True,
                desc="surfid batch",
            )

    def update(self, status: Status) -> None:
        self.counts[status] += 1
        if self.bar is not None:
            self.bar.set_postfix_str(
                " ".join(f"{k}={v}" for k, v in self.counts.items()), refresh=False
            )
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _import_summary_libraries() -> None:
    with contextlib.suppress(Exception):
        import matplotlib.backends.backend_agg  # noqa: F401
        import pandas  # noqa: F401
        import pyarrow.parquet  # noqa: F401


def execute(
    client: Any,
    tasks: Sequence[SessionTask],
    *,
    on_result: Callable[[SessionResult], None] | None = None,
    function: Callable[[SessionTask], SessionResult] = run_session,
    timeout: float | None = None,
) -> list[SessionResult]:
    """Submit one task per session to ``client`` and gather them as they complete.

    ``timeout`` [s] stops a session that runs longer (:func:`run_guarded`); it is
    then a failed session with ``timed_out`` set, and the batch goes on.
    """
    from distributed import as_completed

    if not tasks:
        return []
    token = secrets.token_hex(4)
    # one graph update for all sessions (client.map), keys readable on a dashboard
    keys = [f"surfid-session-{t.session_id}-{token}" for t in tasks]
    futures = dict(
        zip(
            client.map(
                functools.partial(run_guarded, function=function, timeout=timeout),
                list(tasks),
                key=keys,
                pure=False,
                retries=0,
            ),
            tasks,
            strict=True,
        )
    )
    results = []
    for fut in as_completed(list(futures)):
        task = futures.pop(fut)
        try:
            res = fut.result()
        except Exception as err:  # the worker died, or the task could not run at all
            res = _crash_result(task, err)
        fut.release()
        results.append(res)
        if on_result is not None:
            on_result(res)
    return sorted(results, key=lambda r: r.session_id)


def run_batch(
    input_dirs: Sequence[str | os.PathLike[str]],
    pipeline: Pipeline | str | os.PathLike[str],
    outdir: str | os.PathLike[str],
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    prune: bool = False,
    retry_failed: bool = False,
    verbose: bool = False,
) -> BatchResult:
    """Run ``pipeline`` on every session below ``input_dirs``, writing into ``outdir``.

    Parameters
    ----------
    input_dirs : sequence of path-like
        Lab archive folders.
    pipeline : Pipeline or path-like
        The pipeline (or its TOML file).
    outdir : path-like
        Output folder (created); see ``docs/batch.md`` for its layout.
    jobs : int, optional
        Worker processes of the local cluster (default: one per core).
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:8786``); every
        worker must see the input and output paths.
    progress : bool
        Show a progress bar on stderr.
    prune : bool
        Remove session folders whose input is no longer selected.
    retry_failed : bool
        Rerun the sessions that failed in the previous run although nothing changed
        (by default they are reported as failed again without rerunning them; those
        whose worker crashed are always retried).
    verbose : bool
        Let Dask log warnings.

    Returns
    -------
    BatchResult

    Raises
    ------
    PipelineError
        Invalid pipeline file, missing input folder, ``outdir`` locked by
        another batch, ``outdir`` not empty and not a batch output folder, or no
        scheduler at ``scheduler``.
    InputOverwriteError
        ``outdir`` is an input folder or holds one (it may lie inside one).
    """
    from surfid._files import check_output_path, guard_outputs, output_error

    t0 = time.perf_counter()
    pipe = pipeline if isinstance(pipeline, Pipeline) else load_pipeline(pipeline)
    out = Path(outdir).resolve()
    check_output_path(out, folder=True)
    # OUTDIR may lie inside an input folder (it is skipped there), but must not be
    # one, nor hold one: a rerun, --prune and the failure logs rewrite what is in it
    guard_outputs([out], input_dirs, folder=True, inside_ok=True)
    if (
        out.is_dir()
        and any(out.iterdir())
        and not ((out / ".lock").exists() or is_batch_outdir(out))
    ):
        raise PipelineError(
            f"{out}: exists, is not empty and is not the output folder of a surfid "
            "batch; choose a new or empty folder"
        )
    notes: list[str] = []
    tasks = discover_sessions(input_dirs, pipe, out, notes)
    timeout = pipe.batch.session_timeout_s or None
    for robot, sha in {(t.robot, t.robot_sha256) for t in tasks}:
        _load_robot(robot, sha)  # a bad robot file fails the batch, once, here
    # connect first: a batch that cannot start leaves no OUTDIR behind
    with dask_client(jobs, scheduler, verbose) as client:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as err:  # an immutable or read-only parent, a full disk
            raise output_error(err, out, "cannot create the output folder") from None
        with _lock(out):
            clean_stale(out)
            (out / "sessions").mkdir(exist_ok=True)
            if not retry_failed:
                tasks = _known_failures(out, tasks, timeout)
            # the summary's libraries load on the client while the workers compute
            threading.Thread(target=_import_summary_libraries, daemon=True).start()
            bar = _Progress(len(tasks), progress)
            try:
                results = execute(
                    client,
                    tasks,
                    on_result=lambda r: bar.update(r.status),
                    timeout=timeout,
                )
            finally:
                bar.close()
            clean_stale(out)
            if prune:
                keep = {t.session_id for t in tasks}
                for p in (out / "sessions").iterdir():
                    if p.is_dir() and p.name not in keep:
                        remove_dir(p)
            _write_failure_logs(out, tasks, results, timeout)
            if "workcell" in pipe.steps:
                _write_workcell(out, pipe, results)
            write_summary(out, pipe, results, notes)
    return BatchResult(
        outdir=str(out),
        sessions=tuple(results),
        seconds=time.perf_counter() - t0,
        notes=tuple(notes),
        pipeline=pipe.path,
    )


def _write_workcell(
    out: Path, pipe: Pipeline, results: Sequence[SessionResult]
) -> None:
    """The ``workcell`` step: the frames of every fitted surface, in session order."""
    import dataclasses

    from surfid.cell.files import cell_toml, rapid_module, ros2_static_yaml
    from surfid.cell.frames import frames_from_report

    frames, sources, robots = [], [], set()
    for r in sorted(results, key=lambda r: r.session_id):
        if r.status == "failed" or not r.report:
            continue
        robots.add(str((r.manifest or {}).get("robot", "")))
        found = frames_from_report(r.report, source=r.key)
        for i, f in enumerate(found):
            suffix = f"_{i}" if len(found) > 1 else ""
            frames.append(dataclasses.replace(f, name=f"{r.session_id}{suffix}"))
        if found:
            sources.append(r.key)
    folder = out / "workcell"
    folder.mkdir(exist_ok=True)
    robot = robots.pop() if len(robots) == 1 else ", ".join(sorted(robots))
    texts = {
        "cell.toml": cell_toml(
            frames,
            robot=Path(robot).stem if os.path.isabs(robot) else robot,
            sources=sources,
            comments=[
                f"pipeline: {Path(pipe.path).name}; one object per surface fitted in "
                "the batch, named after its session"
            ],
        )
    }
    if pipe.workcell.rapid:
        texts["cell.mod"] = rapid_module(frames, sources=sources)
    if pipe.workcell.ros2:
        texts["static_transforms.yaml"] = ros2_static_yaml(frames)
    for p in folder.iterdir():
        if p.is_file() and p.name not in texts:
            p.unlink()
    for name, text in texts.items():
        atomic_write_bytes(folder / name, text.encode("utf-8"))
