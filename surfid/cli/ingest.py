"""``surfid ingest`` and ``surfid info``: lab logs to session files, and summaries.

Heavy libraries (numpy, the readers) are imported inside the command bodies,
so ``surfid --help`` stays instant. Session files: ``docs/session-file.md``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import click

from surfid.cli.options import (
    json_opt,
    load_robot_or_fail,
    make_read_options,
    overwrite_opt,
    read_options_opt,
    robot_opt,
    strict_opt,
)
from surfid.errors import SurfidError

format_opt = click.option(
    "--format",
    "fmt",
    default=None,
    metavar="NAME",
    help="Log format (exc, mat, plog, mcap, session); detected if omitted.",
)


def _check_format(fmt: str | None) -> None:
    if fmt is None:
        return
    from surfid.io import available_formats

    names = available_formats()
    if fmt not in names:
        raise click.BadParameter(
            f"expected one of {', '.join(names)}, got {fmt!r}", param_hint="'--format'"
        )


def _stem(path: Path) -> str:
    name = path.name or path.resolve().name
    return name if path.is_dir() else Path(name).stem


def _plan(inputs: list[Path], output: Path) -> tuple[Path, str | None]:
    """The output directory and, with one input, the output file name."""
    from surfid._files import check_names, check_output_path

    check_names(output)
    single = (
        len(inputs) == 1 and not output.is_dir() and not str(output).endswith(os.sep)
    )
    if single:
        if output.suffix.lower() != ".mcap":
            raise click.BadParameter(
                f"expected a .mcap file name or a directory, got {str(output)!r}",
                param_hint="'-o' / '--output'",
            )
        check_output_path(output)
        return output.parent, output.name
    if output.exists() and not output.is_dir():
        raise click.BadParameter(
            f"expected a directory for several inputs, got the file {str(output)!r}",
            param_hint="'-o' / '--output'",
        )
    check_output_path(output, folder=True)
    return output, None


NOTE_KINDS_SHOWN = ("warning", "repair", "skip", "gap", "split", "invalid")
"""Kinds of reader notes ``surfid ingest`` prints, one line each (``--quiet``: none)."""


@click.command("ingest")
@click.argument(
    "logs",
    nargs=-1,
    required=True,
    metavar="LOG...",
    type=click.Path(exists=True, dir_okay=True, path_type=Path),
)
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(path_type=Path),
    metavar="OUT",
    help="Session file (one input) or directory (several inputs).",
)
@robot_opt
@format_opt
@read_options_opt
@strict_opt
@overwrite_opt
@click.option("-q", "--quiet", is_flag=True,
              help="Do not print the reader's repair and warning lines (stderr).")
@click.pass_context
def ingest(
    ctx: click.Context,
    logs: tuple[Path, ...],
    output: Path,
    robot_name: str,
    fmt: str | None,
    skip_bad_lines: bool,
    time_repair: str,
    split_runs: bool,
    strict: bool,
    overwrite: bool,
    quiet: bool,
) -> None:
    """Convert lab logs into canonical session files (ROS 2 MCAP).

    One session per input file and run. With one input, OUT is the session
    file; with several, OUT is a directory and each session is named after its
    input (runs get _run1, _run2 ... suffixes). Existing files are kept unless
    --overwrite is given; an output that is or lies inside an input is refused
    whatever --overwrite says; if any input fails, nothing is written. Each
    repair, skip, gap and warning of the readers is printed on stderr, one
    line each (-q: only the summary line per session).

    Example: surfid ingest sample_logs/*.txt -o sessions/
    """
    from surfid._files import (
        guard_outputs,
        input_paths,
        make_parents,
        output_error,
        remove_created,
        temp_path,
    )
    from surfid.io import read_log
    from surfid.io.session_file import write_session
    from surfid.io.session_stream import SessionStream, streaming

    quiet = quiet or bool((ctx.find_root().params or {}).get("quiet"))
    _check_format(fmt)
    inputs = list(logs)
    out_dir, single_name = _plan(inputs, output)
    robot = load_robot_or_fail(robot_name)
    protected = input_paths(*inputs, robot_name)
    guard_outputs([output] if single_name else [], protected)
    options = make_read_options(skip_bad_lines, time_repair, split_runs, strict)
    created = None  # the topmost folder this command creates, removed on failure
    staged: list[tuple[Path, Path, str, Path, list]] = []  # (tmp, final, summary, input, notes)
    planned: dict[Path, Path] = {}
    temps: list[Path] = []  # every temporary name handed out, removed on failure
    try:
        for src in inputs:
            # the session's chunks are made while the log is parsed (Exc_handler
            # logs), and used if the run is exactly what was read
            stream = SessionStream(robot, extra=contact_extra(robot))
            try:
                with streaming(stream):
                    runs = read_log(src, robot, format=fmt, options=options)
            except SurfidError:
                raise
            except (OSError, ValueError) as err:
                raise SurfidError(f"{src}: {err}") from err
            if not runs:
                raise SurfidError(f"{src}: no samples to ingest")
            for log in runs:
                final = _name(out_dir, single_name, src, log.run, len(runs))
                guard_outputs([final], protected)
                if final in planned:
                    raise SurfidError(
                        f"{src}: output {final} would also be written for "
                        f"{planned[final]}; "
                        "rename one of the inputs"
                    )
                if final.exists() and not overwrite:
                    raise SurfidError(
                        f"{final}: exists; pass --overwrite to replace it"
                    )
                planned[final] = src
                if created is None and not out_dir.exists():
                    created = make_parents(out_dir / "x")
                tmp = temp_path(final, ".ingest")
                temps.append(tmp)
                try:
                    write_session(log, tmp, robot, options=options, stream=stream)
                except SurfidError:
                    raise
                except OSError as err:
                    raise output_error(err, final) from err
                except ValueError as err:
                    raise SurfidError(f"{src}: cannot write {final}: {err}") from err
                notes = [n for n in log.notes if n.kind in NOTE_KINDS_SHOWN]
                staged.append((tmp, final, _brief(log), src, notes))
        for _, final, _, _, _ in staged:
            if final.exists() and not overwrite:
                raise SurfidError(f"{final}: exists; pass --overwrite to replace it")
        for tmp, final, _, _, _ in staged:
            try:
                os.replace(tmp, final)
            except OSError as err:
                raise output_error(err, final) from err
    except BaseException:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
        remove_created(created)
        raise
    for _, final, brief, src, notes in staged:
        click.echo(f"{src} -> {final}: {brief}")
        if not quiet:
            for n in notes:
                click.echo(f"  {n.kind}: {n.message}", err=True)


def _name(out_dir: Path, single: str | None, src: Path, run: int, n_runs: int) -> Path:
    if single is not None:
        base, suffix = Path(single).stem, Path(single).suffix
    else:
        base, suffix = _stem(src), ".mcap"
    if n_runs > 1:
        base += f"_run{run + 1}"
    return out_dir / f"{base}{suffix}"


def _brief(log) -> str:
    import numpy as np

    bad = int(np.count_nonzero(~log.valid))
    warn = sum(
        1 for n in log.notes if n.kind in ("warning", "repair", "skip", "gap", "split")
    )
    return (
        f"{log.n} samples, {log.duration:.3f} s, {bad} invalid, "
        f"{len(log.notes)} notes ({warn} warnings/repairs)"
    )


# ---------------------------------------------------------------------------
# info


@click.command("info")
@click.argument(
    "path",
    metavar="SESSION_OR_LOG",
    type=click.Path(exists=True, dir_okay=True, path_type=Path),
)
@robot_opt
@format_opt
@strict_opt
@json_opt
def info(path: Path, robot_name: str, fmt: str | None, strict: bool, as_json: bool) -> None:
    """Summarise a session file or a lab log.

    Duration, sample rate, gaps, joint ranges, force and moment ranges,
    invalid samples and the provenance notes of every run, with a warning
    for every stuck, clipped or frozen channel (which fit refuses). Human output uses
    degrees, N and N·m; --json gives SI (rad, s, N, N·m).

    Example: surfid info sessions/circle150.mcap --json
    """
    from surfid.io import check_input, detect_format, read_log

    _check_format(fmt)
    robot = load_robot_or_fail(robot_name)
    check_input(path)  # a named pipe or a device would block: refused unopened
    name = fmt or detect_format(path)
    session: dict[str, Any] | None = None
    if name == "session":
        from surfid.io.base import ReadOptions
        from surfid.io.runs import check_time, revalidate
        from surfid.io.session_file import read_session

        log, meta = read_session(path, strict=strict)
        log = check_time(log, ReadOptions(), str(path))  # as every reader checks
        runs = [revalidate(log, robot, str(path))]
        session = {
            "format_version": meta.format_version,
            "surfid_version": meta.surfid_version,
            "robot": meta.robot_name,
            "robot_source": meta.robot_source,
            "time_origin_ns": meta.time_origin_ns,
            "topics": dict(meta.topics),
            "reader_options": dict(meta.reader_options),
            "fast_read": meta.fast_path,
            "recovery": meta.recovery or None,
        }
    else:
        from surfid.io.base import ReadOptions

        runs = read_log(path, robot, format=name, options=ReadOptions(strict=strict))
    from surfid.io.faults import fault_notes

    runs = [log.with_notes(*fault_notes(log, robot)) for log in runs]  # warnings only
    report = {
        "path": str(path),
        "format": name,
        "session": session,
        "runs": [_summary(log, robot) for log in runs],
    }
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        click.echo(_human(report))


def _summary(log, robot) -> dict[str, Any]:
    import numpy as np

    out: dict[str, Any] = {
        "run": log.run,
        "source": log.source,
        "source_sha256": log.source_sha256,
        "format": log.format,
        "robot": log.robot,
        "samples": log.n,
        "invalid_samples": int(np.count_nonzero(~log.valid)),
        "t_start": float(log.t[0]) if log.n else None,
        "t_end": float(log.t[-1]) if log.n else None,
        "duration": log.duration,
        "meta": dict(log.meta),
        "notes": [n.to_dict() for n in log.notes],
    }
    rate: dict[str, Any] = {
        "period": None,
        "rate": None,
        "min_step": None,
        "max_step": None,
    }
    gaps: dict[str, Any] = {"count": 0, "lost_samples": 0, "largest": None, "first": []}
    if log.n > 1:
        d = np.diff(log.t)
        period = float(np.median(d))
        rate = {
            "period": period,
            "rate": 1.0 / period,
            "min_step": float(d.min()),
            "max_step": float(d.max()),
        }
        g = np.flatnonzero(d > 1.5 * period)
        if g.size:
            gaps = {
                "count": int(g.size),
                "lost_samples": int(np.sum(np.round(d[g] / period)) - g.size),
                "largest": float(d[g].max()),
                "first": [{"t": float(log.t[i]), "step": float(d[i])} for i in g[:10]],
            }
    out["sampling"] = rate
    out["gaps"] = gaps
    ok = log.valid

    def ranges(a) -> list[list[float]] | None:
        if a is None or not ok.any():
            return None
        v = a[ok]
        return [
            [float(x), float(y)]
            for x, y in zip(np.nanmin(v, 0), np.nanmax(v, 0), strict=True)
        ]

    out["joint_names"] = list(robot.joint_names)
    out["joint_ranges"] = ranges(log.q)
    out["force_ranges"] = ranges(log.wrench[:, :3])
    out["moment_ranges"] = ranges(log.wrench[:, 3:])
    out["has"] = {k: getattr(log, k) is not None for k in ("q_ref", "qd", "tau")}
    return out


def _human(report: dict[str, Any]) -> str:
    import math

    lines = [f"{report['path']}  (format {report['format']})"]
    sess = report["session"]
    if sess:
        topics = ", ".join(f"{t} {c}" for t, c in sess["topics"].items())
        lines.append(
            f"  session     format {sess['format_version']}, surfid "
            f"{sess['surfid_version']}, robot {sess['robot']}"
        )
        lines.append(f"  topics      {topics}")
    for r in report["runs"]:
        lines.append(
            f"  run {r['run']}: {r['samples']} samples from {r['source'] or '-'} "
            f"({r['format'] or '-'}, robot {r['robot'] or '-'})"
        )
        if r["samples"] == 0:
            continue
        lines.append(
            f"    time      {r['t_start']:.3f} .. {r['t_end']:.3f} s "
            f"(duration {r['duration']:.3f} s)"
        )
        s = r["sampling"]
        if s["period"]:
            lines.append(
                f"    rate      {s['rate']:.4g} Hz (period {s['period'] * 1e3:.4g} ms;"
                f" steps {s['min_step'] * 1e3:.4g} .. {s['max_step'] * 1e3:.4g} ms)"
            )
        g = r["gaps"]
        if g["count"]:
            first = g["first"][0]
            lines.append(
                f"    gaps      {g['count']} (about {g['lost_samples']} lost samples;"
                f" largest {g['largest'] * 1e3:.4g} ms; first after "
                f"t = {first['t']:.3f} s)"
            )
        else:
            lines.append("    gaps      none")
        lines.append(f"    invalid   {r['invalid_samples']} samples")
        if r["joint_ranges"]:
            lines.append("    joints [deg]       min        max")
            for name, (lo, hi) in zip(r["joint_names"], r["joint_ranges"], strict=True):
                lines.append(
                    f"      {name:<10} {math.degrees(lo):10.3f} "
                    f"{math.degrees(hi):10.3f}"
                )
            for label, key, unit in (
                ("force", "force_ranges", "N"),
                ("moment", "moment_ranges", "N·m"),
            ):
                axes = ("x", "y", "z")
                parts = [
                    f"{label[0]}{a} {lo + 0.0:.4g} .. {hi + 0.0:.4g}"
                    for a, (lo, hi) in zip(axes, r[key], strict=True)
                ]
                lines.append(f"    {label + ' [' + unit + ']':<14} " + ", ".join(parts))
        notes = r["notes"]
        lines.append(f"    notes     {len(notes)}")
        for n in notes:
            lines.append(f"      {n['kind']}: {n['message']}")
    return "\n".join(lines)


__all__ = ["info", "ingest"]


def contact_topic(log, robot) -> dict:
    """The gravity-compensated contact wrench as the session's ``/wrench_contact`` topic.

    Uses the payload of the robot description (recorded in the session's
    ``robot`` metadata); samples with NaN/Inf stay NaN. Computed in blocks of
    :data:`surfid.io.session_stream.EXTRA_BLOCK` samples, as the streaming
    writer computes it.
    """
    from surfid.io.session_stream import SessionStream

    return SessionStream(robot, extra=contact_extra(robot)).extra_topics(log)


def contact_extra(robot):
    """``("/wrench_contact", "sensor", fn)``: the extra topic of a session, for
    :class:`~surfid.io.session_stream.SessionStream`."""
    import functools

    return "/wrench_contact", "sensor", functools.partial(_contact_rows, robot)


def _contact_rows(robot, q, wrench):
    """Contact wrench of rows (q, wrench); NaN where a value is not finite."""
    import numpy as np

    from surfid.wrench.gravity import compensate_gravity

    w = np.full(wrench.shape, np.nan)
    ok = np.isfinite(q).all(axis=1) & np.isfinite(wrench).all(axis=1)
    if ok.any():
        w[ok] = compensate_gravity(robot, q[ok], wrench[ok])
    return w
