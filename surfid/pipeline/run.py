"""The pipeline's stage order, written once: :func:`analyse_logs`,
:func:`identify` and :func:`run_fit`.

Per run: poses and wrench (:mod:`surfid.pipeline.wrench`), then contacts
(:mod:`surfid.pipeline.contact`); over all runs: the fit
(:mod:`surfid.pipeline.fit`), the report (:mod:`surfid.report.assemble`) and
the outputs (:mod:`surfid.pipeline.outputs`).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from surfid.errors import FitError, PipelineError, SurfidError, name_input
from surfid.fit.primitives import KINDS
from surfid.io.records import ProbeLog
from surfid.pipeline.notes import Collector, FitReport
from surfid.pipeline.options import STEPS, FitOptions, Progress

__all__ = ["analyse_logs", "identify", "run_fit"]


def _stepper(progress: Progress | None):
    def step(name: str) -> None:
        if progress is not None:
            progress(name, STEPS.index(name), len(STEPS))
    return step


def _segment_params(opts: FitOptions):
    from surfid.contact import SegmentParams

    kw = {}
    if opts.enter_force is not None:
        kw["enter_force"] = float(opts.enter_force)
    if opts.exit_force is not None:
        kw["exit_force"] = float(opts.exit_force)
    return SegmentParams(**kw)


def _runs(logs: Sequence[ProbeLog], robot, opts: FitOptions, cutoff: float, params,
          col: Collector) -> list[tuple]:
    """Stages 2-4 run by run: ``(log, RunWrench, RunContact)`` of every run processed."""
    from surfid.pipeline.contact import contact_stage
    from surfid.pipeline.wrench import wrench_stage
    from surfid.wrench.gravity import reset_wrench

    reset = reset_wrench(robot)  # the same for every run
    done = []
    for i, log in enumerate(logs):
        run = i if len(logs) > 1 else None
        staged = wrench_stage(i, log, robot, cutoff=cutoff, enter_force=params.enter_force,
                              exit_force=params.exit_force, remove_bias=opts.remove_bias,
                              reset=reset, run=run, col=col)
        if staged is None:
            continue
        poses, wrench = staged
        contact = contact_stage(i, log, poses, wrench, robot, params=params,
                                estimator=opts.estimator, remove_friction=opts.remove_friction,
                                run=run, col=col)
        done.append((log, wrench, contact))
    return done


def analyse_logs(logs: Sequence[ProbeLog], robot, *, kinds: Sequence[str] = KINDS,
                 seed: int | np.random.Generator | None = 0, options: FitOptions | None = None,
                 progress: Progress | None = None, collector: Collector | None = None):
    """Steps 2–6 of the pipeline on logs already read.

    Parameters
    ----------
    logs : sequence of ProbeLog
        The runs of one input.
    robot : RobotModel
    kinds : sequence of {"plane", "cylinder", "sphere"}
        Candidate surface kinds.
    seed : int, Generator or None
        Random source of the fitter.
    options : FitOptions, optional
    progress : callable, optional
        ``progress(step, index, n_steps)``.
    collector : optional
        Internal: gathers notes and timings.

    Returns
    -------
    data : surfid.report.FitData
    contact : dict
        The report's ``contact`` section.
    wrench : dict
        The report's ``wrench`` section.

    Raises
    ------
    FitError
        If no run has any usable contact sample.
    SensorFaultError
        A run has a stuck or clipped sensor channel, or a joint that does
        not move while its reference does (:func:`surfid.io.faults.check_faults`).
    """
    from surfid.contact.points import ContactPoints
    from surfid.io.faults import check_faults
    from surfid.pipeline.contact import check_points, disagreement_note, thin_points
    from surfid.pipeline.fit import fit_notes, fit_stage
    from surfid.report import assemble
    from surfid.wrench.filtering import DEFAULT_CUTOFF_HZ

    opts = (options or FitOptions()).with_floor_from(robot)
    col = collector or Collector()
    if [k for k in kinds if k not in KINDS] or not kinds:
        raise PipelineError(f"kinds: expected a non-empty subset of {', '.join(KINDS)}, "
                            f"got {', '.join(kinds) or 'nothing'}")
    check_faults(logs, robot, action="fit")  # a stuck, clipped or frozen channel
    cutoff = DEFAULT_CUTOFF_HZ if opts.cutoff_hz is None else float(opts.cutoff_hz)
    params = _segment_params(opts)
    step = _stepper(progress)
    step("wrench")
    done = _runs(logs, robot, opts, cutoff, params, col)
    for name in ("filter", "segment", "geometry"):
        step(name)
    if not done:
        raise FitError("no run with enough samples to process")
    done_logs, wrenches, contacts = (list(x) for x in zip(*done, strict=True))
    points = ContactPoints.concat([c.points for c in contacts])
    check_points(done_logs, contacts, points, params)
    points = thin_points(points, opts.max_points, col)
    step("fit")
    with col.timed("fit"):
        fits, inflation = fit_stage(points, robot, kinds=kinds, seed=seed, opts=opts, col=col)
    n_left = fit_notes(fits, points.points, kinds=kinds, opts=opts, col=col)
    thresholds = {"enter_force_N": params.enter_force, "exit_force_N": params.exit_force}
    data = assemble.fit_data(done_logs, wrenches, contacts, points, fits=fits,
                             inflation=inflation, thresholds=thresholds, robot=robot)
    contact = assemble.contact_section(done_logs, contacts, n_points=points.n,
                                       n_unassigned=n_left, thresholds=params.to_dict(),
                                       estimator=opts.estimator, n_used=int(data.used.sum()))
    disagreement_note(contact["normals"]["disagreement_rad"], col)
    biased = ([(c.run, w) for w, c in zip(wrenches, contacts, strict=True)]
              if opts.remove_bias else [])
    return data, contact, assemble.wrench_section(biased, cutoff)


def identify(input_path: str | os.PathLike[str], *, robot, kinds: Sequence[str] = KINDS,
             nominal: str | os.PathLike[str] | None = None, seed: int = 0,
             progress: Progress | None = None, format: str | None = None,
             options: FitOptions | None = None, read_options=None,
             logs: Sequence[ProbeLog] | None = None,
             _collector: Collector | None = None) -> FitReport:
    """Steps 1–6 of :func:`run_fit` without writing anything.

    Parameters are those of :func:`run_fit`. The returned report has no
    ``outputs`` and its ``outdir`` is None; ``report["warnings"]`` holds
    every note gathered.
    """
    from surfid.pipeline.read import load_nominals, read_runs
    from surfid.report import assemble
    from surfid.report.schema import json_safe

    opts = (options or FitOptions()).with_floor_from(robot)
    input_path = Path(input_path)
    col = Collector() if _collector is None else _collector
    started = time.perf_counter()
    nominals = load_nominals(nominal, robot)
    _stepper(progress)("read")
    with col.timed("read"):
        logs, fmt = read_runs(input_path, robot, format=format, read_options=read_options,
                              logs=logs)
    try:
        data, contact, wrench = analyse_logs(logs, robot, kinds=kinds, seed=seed,
                                             options=opts, progress=progress, collector=col)
    except SurfidError as err:  # "no contact found ...": say in which input
        raise name_input(err, input_path) from None
    surfaces, frames, nominal_section, notes = assemble.surfaces_section(
        data, nominals, source=str(input_path))
    for kind, step, message in notes:
        col.add(kind, step, message)
    if nominal_section is not None:
        nominal_section = {"path": str(nominal), **nominal_section}
    report = assemble.report_dict(input=assemble.input_section(input_path, fmt, logs),
                                  robot=robot, settings={"kinds": list(kinds), "seed": seed,
                                                         **opts.to_dict()},
                                  wrench=wrench, contact=contact, surfaces=surfaces,
                                  nominal=nominal_section)
    report["warnings"] = list(col.notes)
    col.timing["identify"] = time.perf_counter() - started
    report["timing_s"] = assemble.timings(col.timing)
    return FitReport(report=json_safe(report), outdir=None, files=(), fits=data.fits, data=data,
                     frames=tuple(frames))


def run_fit(input_path: str | os.PathLike[str], outdir: str | os.PathLike[str], *, robot,
            kinds: Sequence[str] = KINDS, nominal: str | os.PathLike[str] | None = None,
            seed: int = 0, progress: Progress | None = None, format: str | None = None,
            overwrite: bool = False, options: FitOptions | None = None, read_options=None,
            logs: Sequence[ProbeLog] | None = None) -> FitReport:
    """Identify the surfaces probed in a log and write every output into ``outdir``.

    Parameters
    ----------
    input_path : path-like
        A raw lab log in any supported format (ingested on the fly) or a
        session file.
    outdir : path-like
        Output folder; must not exist or be empty unless ``overwrite``.
    robot : RobotModel
        The work cell.
    kinds : sequence of {"plane", "cylinder", "sphere"}
        Candidate surface kinds.
    nominal : path-like, optional
        Nominal placement of the surfaces (``docs/fit.md``; a simulator scene
        TOML works as it is).
    seed : int
        Seed of the random steps (RANSAC).
    progress : callable, optional
        ``progress(step, index, n_steps)``, called as each of :data:`STEPS`
        starts.
    format : str, optional
        Reader name; detected from the content by default.
    overwrite : bool
        Replace an existing non-empty ``outdir``.
    options : FitOptions, optional
    read_options : surfid.io.base.ReadOptions, optional
        Defect handling of the reader (``--skip-bad-lines``, ``--time-repair``,
        ``--split-runs``); the default raises on every defect.
    logs : sequence of ProbeLog, optional
        The runs of ``input_path`` already read (with ``read_options``), so
        a caller that read them (a batch's ingest step) does not read the
        file twice; ``input_path`` still names the input in the report.

    Returns
    -------
    FitReport

    Raises
    ------
    SurfidError
        Unreadable or unrecognised input (``UnknownFormatError``,
        ``LogFormatError``), a bad nominal file, an existing output folder, or
        no contact at all (``FitError``). Nothing is left in ``outdir`` then.
    """
    from surfid._files import input_paths
    from surfid.pipeline.outputs import prepare_outdir

    opts = (options or FitOptions()).with_floor_from(robot)
    given_outdir = Path(outdir)
    outdir = Path(os.path.abspath(outdir))
    input_path = Path(input_path)
    started = time.perf_counter()
    prepare_outdir(outdir, overwrite, input_paths(input_path, nominal, getattr(robot, "source",
                                                                                None)))
    col = Collector()
    result = identify(input_path, robot=robot, kinds=kinds, nominal=nominal, seed=seed,
                      progress=progress, format=format, options=opts,
                      read_options=read_options, logs=logs, _collector=col)
    _stepper(progress)("outputs")
    report = _write_all(outdir, dict(result.report), result, opts, col, robot, input_path,
                        started)
    written = tuple(sorted(given_outdir / name for name in report["outputs"]))
    return FitReport(report=report, outdir=given_outdir, files=written, fits=result.fits,
                     data=result.data, frames=result.frames)


def _write_all(outdir: Path, report: dict, result: FitReport, opts: FitOptions, col: Collector,
               robot, input_path: Path, started: float) -> dict:
    """Write every output into a temporary folder and move it into place at the end;
    nothing is left behind (not even created parents) if anything fails."""
    import json

    import surfid.pipeline as package  # its _write_outputs (a test interrupts it there)
    from surfid._files import make_parents, output_error, remove_created
    from surfid.pipeline.outputs import make_tmpdir, move_into_place
    from surfid.report import assemble
    from surfid.report.schema import json_safe

    created = make_parents(outdir)  # undone below if anything fails
    try:
        tmp = make_tmpdir(outdir)
        try:
            files = package._write_outputs(tmp, report, result.data, result.frames, opts, col,
                                           robot, input_path)
            report["warnings"] = col.notes
            report["outputs"] = [*sorted(p.name for p in files), "report.json"]
            col.timing["total"] = time.perf_counter() - started
            report["timing_s"] = assemble.timings(col.timing)
            report = json_safe(report)
            (tmp / "report.json").write_text(
                json.dumps(report, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
            move_into_place(tmp, outdir)
        except BaseException as err:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(err, OSError):
                raise output_error(err, outdir) from err
            raise
    except BaseException:
        remove_created(created)
        raise
    return report
