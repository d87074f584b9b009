"""The failure list of a batch: ``failures.csv``, one log per failed session.

And which earlier failures are known (same input, pipeline, robot file and
version), so that a rerun does not repeat them. Used by
:func:`surfid.batch.engine.run_batch`; see ``docs/batch.md``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

from surfid import __version__
from surfid.batch.files import atomic_write_bytes
from surfid.batch.session import KnownFailure, SessionResult, SessionTask

FAILURE_COLUMNS = (
    "session",
    "input",
    "error",
    "log",
    "kind",
    "input_sha256",
    "pipeline_sha256",
    "robot_sha256",
    "surfid_version",
    "timeout_s",
)
"""Columns of ``failures.csv``; ``kind`` is ``error`` (an exception, reproducible),
``timeout`` (stopped after ``timeout_s``; not rerun while the input and the timeout
are unchanged) or ``crash`` (the worker died; retried on the next run)."""


def _log_text(r: SessionResult) -> str:
    head = f"session: {r.session_id}\ninput: {r.input_path}\nerror: {r.error}"
    return f"{head}\n\n{r.traceback}"


def _failure_kind(r: SessionResult) -> str:
    if r.timed_out:
        return "timeout"
    return "error" if r.input_sha256 else "crash"


def _write_failure_logs(
    outdir: Path,
    tasks: Sequence[SessionTask],
    results: Sequence[SessionResult],
    timeout: float | None = None,
) -> None:
    logs = outdir / "logs"
    logs.mkdir(exist_ok=True)
    failed = {r.session_id: r for r in results if r.status == "failed"}
    by_id = {t.session_id: t for t in tasks}
    for p in logs.iterdir():
        if p.suffix == ".log" and p.stem not in failed:
            p.unlink(missing_ok=True)
    for sid, r in failed.items():
        atomic_write_bytes(logs / f"{sid}.log", _log_text(r).encode("utf-8"))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FAILURE_COLUMNS)
    for sid, r in failed.items():
        t = by_id[sid]
        kind = _failure_kind(r)
        w.writerow(
            [
                sid,
                r.key,
                r.error,
                f"logs/{sid}.log",
                kind,
                r.input_sha256,
                t.pipeline_sha256,
                t.robot_sha256,
                __version__,
                f"{timeout:g}" if timeout else "",
            ]
        )
    atomic_write_bytes(outdir / "failures.csv", buf.getvalue().encode("utf-8"))


def _known_failures(
    outdir: Path, tasks: Sequence[SessionTask], timeout: float | None = None
) -> list[SessionTask]:
    """``tasks`` with the failures of the previous run attached (same settings only;
    a timeout only while the timeout is unchanged)."""
    import dataclasses

    try:
        with open(outdir / "failures.csv", newline="", encoding="utf-8") as f:
            rows = {r.get("session", ""): r for r in csv.DictReader(f)}
    except (OSError, csv.Error, UnicodeDecodeError):
        return list(tasks)
    out = []
    for t in tasks:
        r = rows.get(t.session_id)
        if (
            r
            and (
                r.get("kind") == "error"
                or (
                    r.get("kind") == "timeout"
                    and r.get("timeout_s") == (f"{timeout:g}" if timeout else "")
                )
            )
            and r.get("input_sha256")
            and r.get("pipeline_sha256") == t.pipeline_sha256
            and r.get("robot_sha256") == t.robot_sha256
            and r.get("surfid_version") == __version__
        ):
            try:
                text = (outdir / "logs" / f"{t.session_id}.log").read_text(
                    encoding="utf-8"
                )
            except (OSError, UnicodeDecodeError):
                text = ""
            head, sep, tb = text.partition("\n\n")
            if sep and f"\nerror: {r['error']}" in head:
                t = dataclasses.replace(
                    t,
                    known_failure=KnownFailure(
                        input_sha256=r["input_sha256"],
                        error=r["error"],
                        traceback=tb,
                        timed_out=r.get("kind") == "timeout",
                    ),
                )
        out.append(t)
    return out
