"""One session: discovery of the sessions, and what a worker does with one.

:func:`discover_sessions` lists the sessions below the input folders
(:class:`SessionTask`, everything a worker needs, picklable). On a worker,
:func:`run_session` skips a session whose folder holds a current manifest
(:func:`verify_session`) or runs the pipeline's steps into a temporary folder,
writes ``manifest.json`` and renames the folder to ``OUTDIR/sessions/<id>/``;
it never raises for a bad input but returns a :class:`SessionResult`. See
``docs/batch.md``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import secrets
import shutil
import time
import traceback
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from surfid import __version__
from surfid.batch.files import (
    TMP_PREFIX,
    file_sha256,
    json_bytes,
    remove_dir,
    robot_sha256,
    swap_dir,
)
from surfid.batch.pipeline_file import Pipeline, glob_regex
from surfid.errors import PipelineError

MANIFEST_VERSION = 1
"""Version of ``manifest.json``."""

MANIFEST = "manifest.json"

Status = Literal["done", "skipped", "failed"]


def session_id(key: str) -> str:
    """Stable folder name of the session at relative path ``key``.

    A readable slug of the path (``/`` becomes ``__``) plus the first ten hex
    digits of the SHA-256 of ``key``, so ids never collide, even on
    case-insensitive file systems.

    Examples
    --------
    >>> session_id("day1/run 01.txt")
    'day1__run_01.txt-894a418cdd'
    """
    slug = re.sub(r"[^A-Za-z0-9._-]+", "_", key.replace("/", "__")).strip("._-")[:80]
    digest = hashlib.sha256(key.encode("utf-8")).hexdigest()[:10]
    return f"{slug or 'session'}-{digest}"


@dataclass(frozen=True, slots=True, kw_only=True)
class SessionTask:
    """One session to process: what a worker needs (everything picklable)."""

    session_id: str
    key: str
    """Relative path (prefixed by the input folder's name if several were given)."""
    input_path: str
    robot: str
    robot_sha256: str
    outdir: str
    pipeline: Pipeline
    pipeline_sha256: str
    known_failure: KnownFailure | None = None
    """How this session failed in the previous run with the same pipeline, robot and
    surfid version: if its input is unchanged it fails again without being rerun."""


@dataclass(frozen=True, slots=True, kw_only=True)
class KnownFailure:
    """A failure recorded in ``failures.csv`` (kind ``error``) with its traceback."""

    input_sha256: str
    error: str
    traceback: str
    timed_out: bool = False


def is_batch_outdir(folder: str | os.PathLike[str]) -> bool:
    """True if ``folder`` looks like the output folder of a ``surfid batch``
    (it holds the batch's lock file and a ``sessions/`` folder)."""
    folder = Path(folder)
    return (folder / ".lock").is_file() and (folder / "sessions").is_dir()


def discover_sessions(
    input_dirs: Sequence[str | os.PathLike[str]],
    pipeline: Pipeline,
    outdir: str | os.PathLike[str],
    notes: list[str] | None = None,
) -> list[SessionTask]:
    """Every file below ``input_dirs`` that the pipeline's input globs select.

    Hidden files and folders (names starting with ``.``), ``outdir`` and the
    output folders of other batches (:func:`is_batch_outdir`) are skipped, and
    so is a selected name that is not a regular file (a FIFO, a device, a
    socket, a broken link: checked with :func:`os.stat`, never opened) or whose
    real path lies inside ``outdir``; each such skip is appended to ``notes``.
    With several input folders, a session's key is ``<folder name>/<relative
    path>``.

    Raises
    ------
    PipelineError
        An input folder does not exist, two input folders share a name, or
        two sessions would share an id.
    """
    import stat

    from surfid._files import file_type

    notes = [] if notes is None else notes
    roots = [Path(d).resolve() for d in input_dirs]
    if not roots:
        raise PipelineError("no input folder given")
    for r in roots:
        if not r.is_dir():
            raise PipelineError(
                f"{r}: input folder does not exist (or is not a folder)"
            )
    names = [r.name for r in roots]
    if len(roots) > 1 and len(set(names)) != len(names):
        raise PipelineError(
            "input folders must have different names (they prefix the "
            f"session ids): {', '.join(map(str, roots))}"
        )
    out = Path(outdir).resolve()
    spec = pipeline.input
    inc = [glob_regex(p, spec.ignore_case) for p in spec.patterns]
    exc = [glob_regex(p, spec.ignore_case) for p in spec.exclude]
    robot_hashes: dict[str, str] = {}
    tasks: dict[str, SessionTask] = {}
    psha = pipeline.sha256
    for root in roots:
        for dirpath, dirnames, filenames in os.walk(root):
            here = Path(dirpath)
            kept = []
            for d in sorted(dirnames):
                if d.startswith(".") or (here / d).resolve() == out:
                    continue
                if is_batch_outdir(here / d):
                    notes.append(f"{here / d}: skipped: the output folder of another "
                                 "surfid batch")
                    continue
                kept.append(d)
            dirnames[:] = kept
            for fname in sorted(filenames):
                if fname.startswith("."):
                    continue
                full = here / fname
                rel = full.relative_to(root).as_posix()
                if not any(r.match(rel) for r in inc) or any(r.match(rel) for r in exc):
                    continue
                try:
                    st = os.stat(full)  # never open: a FIFO would block
                except OSError as err:
                    notes.append(f"{full}: skipped: cannot be read "
                                 f"({err.strerror or type(err).__name__})")
                    continue
                if not stat.S_ISREG(st.st_mode):
                    notes.append(f"{full}: skipped: a {file_type(st)}, not a regular file")
                    continue
                real = Path(os.path.realpath(full))
                if real == out or out in real.parents:
                    notes.append(f"{full}: skipped: it is an output of this batch ({real})")
                    continue
                key = rel if len(roots) == 1 else f"{root.name}/{rel}"
                sid = session_id(key)
                if sid in tasks:
                    raise PipelineError(
                        f"{full}: same session id as {tasks[sid].input_path}"
                    )
                robot = pipeline.robot_for(rel)
                if robot not in robot_hashes:
                    robot_hashes[robot] = robot_sha256(robot)
                tasks[sid] = SessionTask(
                    session_id=sid,
                    key=key,
                    input_path=str(full),
                    robot=robot,
                    robot_sha256=robot_hashes[robot],
                    outdir=str(out),
                    pipeline=pipeline,
                    pipeline_sha256=psha,
                )
    return sorted(tasks.values(), key=lambda t: t.session_id)


# ------------------------------------------------------- one session (worker side)


@dataclass(frozen=True, slots=True, kw_only=True)
class SessionResult:
    """What a worker reports for one session."""

    session_id: str
    key: str
    input_path: str
    status: Status
    error: str = ""
    """One-line error message (failed sessions)."""
    traceback: str = ""
    input_sha256: str = ""
    known: bool = False
    """A failure carried over from the previous run (same input, not recomputed)."""
    manifest: Mapping[str, Any] | None = None
    report: Mapping[str, Any] | None = None
    """The session's ``report.json``, compacted (:func:`compact_report`), or None."""
    seconds: float = 0.0
    timed_out: bool = False
    """The session was stopped after ``[batch] session_timeout_s`` (a failure)."""

    @property
    def outcome(self) -> str:
        """``"ok"``, ``"no surface"`` (the fit ran and identified none: its diagnostic
        report is in the session folder), ``"no fit"`` (no fit step), ``"timeout"`` or
        ``"failed"``."""
        if self.status == "failed":
            return "timeout" if self.timed_out else "failed"
        fit = ((self.manifest or {}).get("steps") or {}).get("fit")
        if fit is None:
            return "no fit"
        return "no surface" if not fit.get("surfaces") else "ok"


REPORT_DROP = ("residuals", "local")
"""Bulky parts of a report's surface entries not sent back to the client."""


def compact_report(report: Mapping[str, Any]) -> dict[str, Any]:
    """What the client needs of a ``report.json``: input, surfaces (without their bulky
    parts), warnings; enough for the summary and the work-cell step."""
    inp = {k: v for k, v in (report.get("input") or {}).items() if k != "runs"}
    surfaces = [
        {k: v for k, v in s.items() if k not in REPORT_DROP}
        for s in report.get("surfaces") or ()
    ]
    return {
        "input": inp,
        "surfaces": surfaces,
        "warnings": list(report.get("warnings") or ()),
    }


def _one_line(err: BaseException) -> str:
    from surfid.errors import SurfidError

    text = str(err) if isinstance(err, SurfidError) else f"{type(err).__name__}: {err}"
    return " ".join(text.split()) or type(err).__name__


_ROBOTS: dict[tuple[str, str], Any] = {}


def _load_robot(robot: str, sha: str):
    """Load a robot once per worker process (keyed by name/path and file hash)."""
    model = _ROBOTS.get((robot, sha))
    if model is None:
        from surfid.robot import load_robot

        model = load_robot(robot)
        _ROBOTS[(robot, sha)] = model
    return model


def _outputs(folder: Path) -> dict[str, dict[str, Any]]:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != MANIFEST:
            out[p.relative_to(folder).as_posix()] = {
                "sha256": file_sha256(p),
                "bytes": p.stat().st_size,
            }
    return out


def verify_session(
    folder: str | os.PathLike[str],
    *,
    input_sha256: str,
    pipeline_sha256: str,
    robot_sha256: str,
) -> dict[str, Any] | None:
    """The manifest of a finished session folder if complete and current, else None.

    Current means: same input SHA-256, pipeline hash, robot hash and surfid
    version, and every output present with its recorded SHA-256 (and no other
    file).
    """
    folder = Path(folder)
    try:
        manifest = json.loads((folder / MANIFEST).read_bytes())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict):
        return None
    try:
        ok = (
            manifest["manifest_version"] == MANIFEST_VERSION
            and manifest["status"] == "ok"
            and manifest["input"]["sha256"] == input_sha256
            and manifest["pipeline_sha256"] == pipeline_sha256
            and manifest["robot_sha256"] == robot_sha256
            and manifest["surfid_version"] == __version__
        )
        if not ok:
            return None
        listed = manifest["outputs"]
        found = {
            p.relative_to(folder).as_posix()
            for p in folder.rglob("*")
            if p.is_file() and p.name != MANIFEST
        }
        if found != set(listed):
            return None
        for rel, meta in listed.items():
            if file_sha256(folder / rel) != meta["sha256"]:
                return None
    except (KeyError, TypeError, OSError):
        return None
    return manifest


def _started(logs, path: Path, report: Mapping[str, Any] | None) -> tuple[str, str]:
    """When the session was recorded: the log header if known, else the file mtime."""
    for log in logs or ():
        for k in ("started", "start", "date"):
            if log.meta.get(k):
                return str(log.meta[k]), "header"
    inp = (report or {}).get("input") or {}
    if isinstance(inp, dict) and inp.get("started"):
        return str(inp["started"]), "header"
    mtime = datetime.fromtimestamp(path.stat().st_mtime, UTC).replace(microsecond=0)
    return mtime.isoformat().replace("+00:00", "Z"), "mtime"


def _run_steps(task: SessionTask, tmp: Path) -> dict[str, Any]:
    """Run the per-session steps, creating the folder ``tmp``; return the step record.

    The fit runs first into the (not yet existing) ``tmp``, as
    :func:`surfid.pipeline.run_fit` builds its output folder itself; the
    session files and ``payload.json`` are added afterwards.
    """
    import dataclasses

    from surfid.io import detect_format, read_log
    from surfid.io.base import ReadOptions

    pipe = task.pipeline
    path = Path(task.input_path)
    robot = _load_robot(task.robot, task.robot_sha256)
    fmt = detect_format(path)
    if pipe.input.formats and fmt not in pipe.input.formats:
        raise PipelineError(
            f"{path}: detected format {fmt!r}, but this pipeline accepts only "
            f"{', '.join(pipe.input.formats)} ([input].formats in {pipe.path})"
        )
    record: dict[str, Any] = {"format": fmt, "steps": {}}
    logs = None
    extra: dict[str, bytes] = {}
    ing = pipe.ingest  # its defect handling applies to every step that reads the log
    options = ReadOptions(
        skip_bad_lines=ing.skip_bad_lines,
        time_repair=ing.time_repair,  # type: ignore[arg-type]
        split_runs=ing.split_runs,
    )
    if {"ingest", "payload", "fit"} & set(pipe.steps):  # read once, for every step
        logs = read_log(path, robot, format=fmt, options=options)
    if "ingest" in pipe.steps:
        record["steps"]["ingest"] = {
            "runs": len(logs),
            "samples": [int(log.n) for log in logs],
        }
    if "payload" in pipe.steps:
        from surfid.calibration import calibrate_payload
        from surfid.errors import CalibrationError

        entry: dict[str, Any] = {"identified": False, "applied": False}
        try:
            cal = calibrate_payload(robot, logs, mount=pipe.payload.mount)
            extra["payload.json"] = json_bytes(cal.to_dict())
            entry["identified"] = True
            if pipe.payload.apply:
                identified = cal.fit.payload()  # raises if mass or COG is unobservable
                robot = dataclasses.replace(robot, payload=identified)
                entry["applied"] = True
                entry["mass_kg"] = float(identified.mass)
        except CalibrationError as err:
            if pipe.payload.required:
                raise
            entry["reason"] = _one_line(err)
        record["steps"]["payload"] = entry
    report = None
    if "fit" in pipe.steps:
        from surfid.pipeline import run_fit

        fit = pipe.fit
        res = run_fit(
            path,
            tmp,
            robot=robot,
            kinds=fit.kinds,
            nominal=fit.nominal,
            seed=fit.seed,
            format=fmt,
            options=fit.options(),
            read_options=options,
            logs=logs,  # as the ingest step read them: the file is read once
        )
        report = res.report
        record["steps"]["fit"] = {
            "surfaces": len(res.surfaces),
            "warnings": len(res.warnings),
        }
    else:
        tmp.mkdir()
    for name, data in extra.items():
        (tmp / name).write_bytes(data)
    if logs is not None and "ingest" in pipe.steps and pipe.ingest.write_session:
        from surfid.io.session_file import write_session

        for i, log in enumerate(logs):
            name = "session.mcap" if len(logs) == 1 else f"session-{i}.mcap"
            write_session(log, tmp / name, robot, options=options)
    started, source = _started(logs, path, report)
    record["started"] = started
    record["time_source"] = source
    return record


def run_session(task: SessionTask) -> SessionResult:
    """Process one session (runs on a worker); never raises for a bad input.

    Skips the session if its folder holds a current manifest
    (:func:`verify_session`); otherwise runs the steps into a temporary
    folder, writes the manifest and renames the folder into place. A failure
    removes any outdated folder of the session and is returned with its
    one-line message and traceback.
    """
    t0 = time.perf_counter()
    final = Path(task.outdir) / "sessions" / task.session_id
    tmp = final.with_name(f"{TMP_PREFIX}{task.session_id}.{secrets.token_hex(4)}")
    input_sha = ""
    try:
        input_sha = file_sha256(task.input_path)
        manifest = verify_session(
            final,
            input_sha256=input_sha,
            pipeline_sha256=task.pipeline_sha256,
            robot_sha256=task.robot_sha256,
        )
        status: Status = "skipped"
        known = task.known_failure
        if manifest is None and known is not None and known.input_sha256 == input_sha:
            return SessionResult(
                session_id=task.session_id,
                key=task.key,
                input_path=task.input_path,
                status="failed",
                error=known.error,
                traceback=known.traceback,
                input_sha256=input_sha,
                known=True,
                timed_out=known.timed_out,
                seconds=time.perf_counter() - t0,
            )
        if manifest is None:
            status = "done"
            record = _run_steps(task, tmp)
            if file_sha256(task.input_path) != input_sha:
                raise PipelineError(
                    f"{task.input_path}: the file changed while it was "
                    "processed (is a logger still writing it?)"
                )
            manifest = {
                "manifest_version": MANIFEST_VERSION,
                "status": "ok",
                "session": task.session_id,
                "key": task.key,
                "input": {
                    "path": task.input_path,
                    "sha256": input_sha,
                    "bytes": Path(task.input_path).stat().st_size,
                    "format": record.pop("format"),
                    "started": record.pop("started"),
                    "time_source": record.pop("time_source"),
                },
                "pipeline": Path(task.pipeline.path).name,
                "pipeline_sha256": task.pipeline_sha256,
                "robot": task.robot,
                "robot_sha256": task.robot_sha256,
                "surfid_version": __version__,
                "steps": record["steps"],
                "outputs": _outputs(tmp),
            }
            (tmp / MANIFEST).write_bytes(json_bytes(manifest))
            swap_dir(tmp, final)
        report = None
        if "report.json" in manifest["outputs"]:
            report = compact_report(json.loads((final / "report.json").read_bytes()))
        return SessionResult(
            session_id=task.session_id,
            key=task.key,
            input_path=task.input_path,
            status=status,
            manifest=manifest,
            report=report,
            seconds=time.perf_counter() - t0,
        )
    except Exception as err:
        shutil.rmtree(tmp, ignore_errors=True)
        with contextlib.suppress(OSError):
            remove_dir(final)
        return SessionResult(
            session_id=task.session_id,
            key=task.key,
            input_path=task.input_path,
            status="failed",
            error=_one_line(err),
            traceback="".join(traceback.format_exception(err)),
            input_sha256=input_sha,
            seconds=time.perf_counter() - t0,
        )
