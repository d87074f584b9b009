"""One session in a worker, guarded: the session timeout and crashes become results.

:func:`run_guarded` runs a session task with the batch's timeout (a worker
process that overruns it exits with :data:`TIMEOUT_EXIT_STATUS`, and a marker
file records the timeout for the next run); the engine
(:mod:`surfid.batch.engine`, where these names are importable too) turns a
crashed worker into a failed result. See ``docs/batch.md``.
"""

from __future__ import annotations

import contextlib
import json
import os
import threading
import traceback
from collections.abc import Callable
from pathlib import Path

from surfid.batch.files import TMP_PREFIX, atomic_write_bytes, file_sha256, json_bytes
from surfid.batch.session import SessionResult, SessionTask, _one_line, run_session

TIMEOUT_EXIT_STATUS = 75
"""Exit status of a worker process stopped by the session timeout."""


def _timeout_marker(task: SessionTask) -> Path:
    """Where a worker records that it stopped ``task`` (removed by :func:`clean_stale`)."""
    return Path(task.outdir) / f"{TMP_PREFIX}timeout-{task.session_id}"


def _timed_out_result(task: SessionTask, timeout: float) -> SessionResult:
    sha = ""
    with contextlib.suppress(Exception):
        sha = file_sha256(task.input_path)
    msg = (
        f"{task.input_path}: timed out after {timeout:g} s and was stopped "
        "([batch] session_timeout_s of the pipeline)"
    )
    return SessionResult(
        session_id=task.session_id,
        key=task.key,
        input_path=task.input_path,
        status="failed",
        error=msg,
        traceback=msg + "\n",
        input_sha256=sha,
        timed_out=True,
        seconds=timeout,
    )


def _recorded_timeout(task: SessionTask) -> float | None:
    """The timeout after which a worker stopped ``task`` in this batch, if it did."""
    try:
        rec = json.loads(_timeout_marker(task).read_bytes())
        if rec.get("session") == task.session_id:
            return float(rec["timeout_s"])
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        pass
    return None


def _expire(marker: Path, session: str, timeout: float) -> None:
    """Record the timeout and end the worker process (a thread cannot be stopped)."""
    try:
        atomic_write_bytes(marker, json_bytes({"session": session, "timeout_s": timeout}))
    finally:
        os._exit(TIMEOUT_EXIT_STATUS)


def run_guarded(
    task: SessionTask,
    *,
    function: Callable[[SessionTask], SessionResult] = run_session,
    timeout: float | None = None,
) -> SessionResult:
    """``function(task)`` on a worker, stopped after ``timeout`` seconds.

    Python cannot stop a running thread, so a session that overruns ends its
    worker process (the nanny starts a new one) after writing a marker in
    OUTDIR; the scheduler retries the task, and the retry, finding the marker,
    returns the timed-out result at once. ``timeout`` None or 0: no limit.
    """
    if not timeout:
        return function(task)
    recorded = _recorded_timeout(task)
    if recorded is not None:
        return _timed_out_result(task, recorded)
    timer = threading.Timer(
        timeout, _expire, args=(_timeout_marker(task), task.session_id, timeout)
    )
    timer.daemon = True
    timer.start()
    try:
        return function(task)
    finally:
        timer.cancel()


def _crash_result(task: SessionTask, err: BaseException) -> SessionResult:
    from distributed import KilledWorker

    recorded = _recorded_timeout(task)
    if recorded is not None:
        return _timed_out_result(task, recorded)
    if isinstance(err, KilledWorker):
        msg = (
            f"{task.input_path}: the worker process died while processing this file "
            "(a crash in native code, os._exit or out of memory)"
        )
        tb = msg + "\n"
    else:
        msg = f"{task.input_path}: {_one_line(err)}"
        tb = "".join(traceback.format_exception(err))
    return SessionResult(
        session_id=task.session_id,
        key=task.key,
        input_path=task.input_path,
        status="failed",
        error=msg,
        traceback=tb,
    )
