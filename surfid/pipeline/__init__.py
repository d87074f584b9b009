"""The ``surfid fit`` pipeline: from a probing log to identified surfaces and outputs.

:func:`run_fit` chains the library steps, run by run:

1. read: any lab log (:func:`surfid.io.read_log`, format detected) or a
   session file, one :class:`~surfid.io.records.ProbeLog` per run;
2. wrench: the slow sensor-bias drift is estimated in free air and removed
   (:func:`surfid.calibration.remove_bias_drift`), then gravity is compensated
   (:func:`surfid.wrench.gravity.compensate_gravity`);
3. filter: zero-phase low-pass of the contact wrench
   (:func:`surfid.wrench.filtering.lowpass_wrench`);
4. segment: contacts by hysteresis on the normal force
   (:func:`surfid.contact.segment_contacts`);
5. geometry: contact points, outward normals and weights
   (:func:`surfid.contact.contact_geometry`);
6. fit: sequential extraction of planes, cylinders and spheres with model
   selection (:func:`surfid.fit.extract_surfaces`), then the comparison with
   the nominal placement if given (:mod:`surfid.cell.frames`);
7. outputs: ``report.json``, ``report.html``, ``surfaces.glb/.ply/.stl``,
   ``contacts.ply`` (+ ``contacts_mesh.ply``), ``scene.mcap``, ``cell.toml``,
   ``cell.mod`` and ``cell_tf.yaml``.

Every repair, skip and doubt of every step (the logs' notes and the
pipeline's own) ends up in the report's ``warnings``. Outputs are written
into a temporary folder beside OUTDIR and moved into place at the very end,
so a failure leaves nothing half-written in OUTDIR. See ``docs/fit.md``.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from surfid.errors import FitError, PipelineError, SurfidError, name_input
from surfid.fit.primitives import KINDS
from surfid.fit.probing import autocorrelation_time
from surfid.io.records import Note, ProbeLog

__all__ = [
    "OUTPUT_FILES",
    "STEPS",
    "FitOptions",
    "FitReport",
    "analyse_logs",
    "autocorrelation_time",
    "identify",
    "run_fit",
]

STEPS = ("read", "wrench", "filter", "segment", "geometry", "fit", "outputs")
"""Step names, in order, as passed to the ``progress`` callback."""

OUTPUT_FILES = (
    "report.json", "report.html", "surfaces.glb", "surfaces.ply", "surfaces.stl",
    "contacts.ply", "contacts_mesh.ply", "scene.mcap", "cell.toml", "cell.mod", "cell_tf.yaml",
)
"""Files :func:`run_fit` may write (``contacts_mesh.ply`` only for dense areas;
the surface meshes only if a surface was found)."""

Progress = Callable[[str, int, int], None]
"""``progress(step, index, n_steps)``, called when a step starts."""


@dataclass(frozen=True, slots=True, kw_only=True)
class FitOptions:
    """Settings of :func:`run_fit` (all SI; defaults in ``docs/fit.md``).

    Attributes
    ----------
    cutoff_hz : float or None
        Wrench low-pass cut-off [Hz]; None: :data:`surfid.wrench.filtering.DEFAULT_CUTOFF_HZ`.
    remove_bias : bool
        Estimate and remove the sensor-bias drift in free air.
    estimator : {"auto", "tool", "force"}
        Normal estimator (:func:`surfid.contact.contact_geometry`).
    remove_friction : bool
        Remove the force component along the sliding direction before taking
        the force direction as the normal (switch off only to see the effect
        of friction left in the normals: the fit's consistency test of
        normals against points, ``docs/fitting.md``, then reports it).
    distance_threshold : float
        Inlier limit on the orthogonal distance [m].
    angle_threshold : float
        Inlier limit on the normal angle [rad].
    min_inliers : int
        Smallest surface accepted [points].
    max_surfaces : int
        Most surfaces extracted.
    max_points : int
        Contact points given to the fitter; more are thinned evenly (the
        report says so).
    enter_force, exit_force : float or None
        Contact hysteresis thresholds [N]; None: the segmentation defaults.
    flatness_tolerance : float or None
        Systematic floor of the model selection [m]: a cylinder or sphere is
        identified only when its sagitta over the probed chord clearly exceeds
        it. Stated without ``flatness_relative`` it is the floor whatever the
        chord; with it, ``min(flatness_tolerance, flatness_relative *
        chord)``. None: the robot description's ``accuracy`` (see
        :meth:`with_floor_from`).
    flatness_relative : float or None
        Relative floor (fraction of the chord); None: the robot description's
        ``accuracy.flatness_relative`` when ``flatness_tolerance`` is None
        too, else none.
    max_radius : float or None
        Largest radius [m] identified as a cylinder or sphere; None: the
        robot description's ``accuracy.max_radius_mm`` (default: no limit).
    write_mesh, write_html, write_mcap, write_cell : bool
        Which optional outputs to write.
    """

    cutoff_hz: float | None = None
    remove_bias: bool = True
    estimator: str = "auto"
    remove_friction: bool = True
    distance_threshold: float = 4e-3
    angle_threshold: float = math.radians(25.0)
    min_inliers: int = 50
    max_surfaces: int = 10
    max_points: int = 20000
    enter_force: float | None = None
    exit_force: float | None = None
    flatness_tolerance: float | None = None
    flatness_relative: float | None = None
    max_radius: float | None = None
    write_mesh: bool = True
    write_html: bool = True
    write_mcap: bool = True
    write_cell: bool = True

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (SI)."""
        return {
            "cutoff_hz": self.cutoff_hz,
            "remove_bias": self.remove_bias,
            "estimator": self.estimator,
            "remove_friction": self.remove_friction,
            "distance_threshold_m": self.distance_threshold,
            "angle_threshold_rad": self.angle_threshold,
            "min_inliers": self.min_inliers,
            "max_surfaces": self.max_surfaces,
            "max_points": self.max_points,
            "enter_force_N": self.enter_force,
            "exit_force_N": self.exit_force,
            "flatness_tolerance_m": self.flatness_tolerance,
            "flatness_relative": self.flatness_relative,
            "max_radius_m": (self.max_radius if self.max_radius is None
                             or math.isfinite(self.max_radius) else None),
        }

    def with_floor_from(self, robot) -> FitOptions:
        """These options with the systematic floor's unset values taken from the
        robot description's ``accuracy`` table.

        With neither ``flatness_tolerance`` nor ``flatness_relative`` set, both
        come from ``accuracy`` (floor ``min(flatness_mm, flatness_relative *
        chord)``: a kinematic bow grows with the extent and is capped by the
        absolute accuracy). A ``flatness_tolerance`` set by the caller is the
        floor in absolute terms: the robot's relative term is not added to it
        (only a ``flatness_relative`` also set by the caller is). A
        ``flatness_relative`` set alone is combined with the robot's
        ``flatness_mm``.
        """
        import dataclasses

        acc = robot.accuracy
        explicit_tol = self.flatness_tolerance is not None
        if self.flatness_relative is not None:
            rel = float(self.flatness_relative)
        elif explicit_tol:
            rel = None  # the caller's tolerance is the floor
        else:
            rel = acc.flatness_relative
        return dataclasses.replace(
            self,
            flatness_tolerance=(float(self.flatness_tolerance) if explicit_tol
                                else acc.flatness),
            flatness_relative=rel,
            max_radius=acc.max_radius if self.max_radius is None else float(self.max_radius),
        )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class FitReport:
    """What :func:`run_fit` produced.

    Attributes
    ----------
    report : dict
        The content of ``report.json`` (SI, JSON-ready).
    outdir : Path or None
        Where the outputs are (None from :func:`identify`).
    files : tuple of Path
        Files written (inside ``outdir``).
    fits : tuple of surfid.fit.SurfaceFit
        The fitted surfaces, in report order.
    data : surfid.report.FitData
        The arrays behind the report.
    """

    report: dict[str, Any]
    outdir: Path | None
    files: tuple[Path, ...] = ()
    fits: tuple[Any, ...] = ()
    data: Any = None

    @property
    def surfaces(self) -> list[dict[str, Any]]:
        """The ``surfaces`` entries of the report."""
        return list(self.report.get("surfaces", []))

    @property
    def warnings(self) -> list[dict[str, Any]]:
        """The ``warnings`` entries of the report."""
        return list(self.report.get("warnings", []))


@dataclass(slots=True)
class _Collector:
    """Notes and timings gathered along the pipeline."""

    notes: list[dict[str, Any]] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)

    def add(self, kind: str, step: str, message: str, *, count: int = 1,
            run: int | None = None, line: int | None = None) -> None:
        d = {"kind": kind, "message": message, "step": step, "line": line, "count": int(count)}
        if run is not None:
            d["run"] = int(run)
        self.notes.append(d)

    def add_note(self, note: Note, run: int | None = None) -> None:
        d = note.to_dict()
        if run is not None:
            d["run"] = int(run)
        self.notes.append(d)


def _sha256(path: Path) -> str:
    from surfid._files import file_sha256

    return file_sha256(path) if path.is_file() else ""


def _read(input_path: Path, robot, fmt: str | None, col: _Collector,
          options=None) -> tuple[list[ProbeLog], str]:
    from surfid.io import detect_format, read_log

    name = fmt or detect_format(input_path)
    logs = read_log(input_path, robot, format=name, options=options)
    if not logs:
        raise PipelineError(f"{input_path}: the reader returned no run")
    return logs, name


def analyse_logs(
    logs: Sequence[ProbeLog],
    robot,
    *,
    kinds: Sequence[str] = KINDS,
    seed: int | np.random.Generator | None = 0,
    options: FitOptions | None = None,
    progress: Progress | None = None,
    collector: _Collector | None = None,
):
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
    from surfid.calibration import remove_bias_drift
    from surfid.contact import SegmentParams, contact_geometry, segment_contacts
    from surfid.errors import CalibrationError
    from surfid.fit import extract_surfaces
    from surfid.fit.consistency import correlated_order
    from surfid.fit.probing import (
        LINE_WIDTH,
        add_offset_covariance,
        inflate_for_correlation,
        line_width,
        merge_patches,
        reselect_models,
    )
    from surfid.fit.select import with_flatness
    from surfid.io.faults import check_faults
    from surfid.report import FitData
    from surfid.wrench.bias import offset_factors
    from surfid.wrench.filtering import DEFAULT_CUTOFF_HZ, lowpass_wrench
    from surfid.wrench.free_air import free_air_samples
    from surfid.wrench.gravity import compensate_gravity

    opts = (options or FitOptions()).with_floor_from(robot)
    col = collector or _Collector()
    unknown = [k for k in kinds if k not in KINDS]
    if unknown or not kinds:
        raise PipelineError(f"kinds: expected a non-empty subset of {', '.join(KINDS)}, "
                            f"got {', '.join(kinds) or 'nothing'}")
    check_faults(logs, robot, action="fit")  # a stuck, clipped or frozen channel
    cutoff = DEFAULT_CUTOFF_HZ if opts.cutoff_hz is None else float(opts.cutoff_hz)
    seg_kw = {}
    if opts.enter_force is not None:
        seg_kw["enter_force"] = float(opts.enter_force)
    if opts.exit_force is not None:
        seg_kw["exit_force"] = float(opts.exit_force)
    seg_params = SegmentParams(**seg_kw)

    def step(name: str) -> None:
        if progress is not None:
            progress(name, STEPS.index(name), len(STEPS))

    per_run = []
    bias_info = []
    bias_by_run: dict[int, Any] = {}
    t_wrench = t_filter = t_segment = t_geometry = 0.0
    step("wrench")
    for i, log in enumerate(logs):
        for note in log.notes:
            col.add_note(note, run=i if len(logs) > 1 else None)
        run = i if len(logs) > 1 else None
        if log.n < 3:
            col.add("skip", "read", f"run {i}: only {log.n} samples, skipped", count=log.n, run=run)
            continue
        n_invalid = int(np.count_nonzero(~log.valid))
        if n_invalid:
            col.add("invalid", "read", f"{n_invalid} invalid samples (NaN/Inf, beyond the "
                    "sensor range or far outside the joint limits) left out",
                    count=n_invalid, run=run)
        t0 = time.perf_counter()
        valid = np.asarray(log.valid, bool)
        bias = None
        free = None
        if opts.remove_bias:
            free = free_air_samples(robot, log, cutoff, seg_params)
            try:
                log, bias = remove_bias_drift(robot, log, free_air=free)
                col.add_note(log.notes[-1], run=run)
                bias_info.append({"run": i, **bias.to_dict()})
            except CalibrationError as err:
                col.add("warning", "wrench", f"sensor bias drift not removed: {err}", run=run)
                bias_info.append({"run": i, "method": None, "error": str(err)})
        q = np.where(valid[:, None], log.q, 0.0)
        comp = compensate_gravity(robot, q, log.wrench)
        comp[~valid] = np.nan
        t1 = time.perf_counter()
        filtered = lowpass_wrench(log.t, comp, cutoff=cutoff, valid=valid)
        t2 = time.perf_counter()
        seg = segment_contacts(log.t, filtered, valid=valid, enter_force=seg_params.enter_force,
                               exit_force=seg_params.exit_force)
        if seg.n_rejected_short:
            col.add("skip", "segment", f"{seg.n_rejected_short} contacts shorter than "
                    f"{seg.params.min_duration:g} s rejected", count=seg.n_rejected_short, run=run)
        if seg.n_rejected_empty:
            col.add("skip", "segment", f"{seg.n_rejected_empty} contacts left empty after "
                    "trimming the touch-down and lift-off transients",
                    count=seg.n_rejected_empty, run=run)
        if not seg.segments:
            fmax = np.nanmax(seg.normal_force) if np.any(np.isfinite(seg.normal_force)) else math.nan
            col.add("warning", "segment", f"run {i}: no contact (largest filtered normal force "
                    f"{fmax:.2f} N, contact starts at {seg.params.enter_force:g} N)", run=run)
        if bias is not None and seg.segments:
            _check_bias_extrapolation(robot, bias, seg, col, run)
        t3 = time.perf_counter()
        geo = contact_geometry(robot, log.t, np.where(valid[:, None], log.q, np.nan), filtered,
                               mask=seg.used, estimator=opts.estimator,
                               remove_friction=opts.remove_friction)
        t4 = time.perf_counter()
        t_wrench += t1 - t0
        t_filter += t2 - t1
        t_segment += t3 - t2
        t_geometry += t4 - t3
        per_run.append((i, log, comp, filtered, seg, geo))
        bias_by_run[i] = (bias, _free_noise(comp, free) if bias is not None else None)
    step("filter")
    step("segment")
    step("geometry")
    col.timing.update(wrench=t_wrench, filter=t_filter, segment=t_segment, geometry=t_geometry)

    if not per_run:
        raise FitError("no run with enough samples to process")

    # gather the arrays of all runs
    t_all, run_all, q_all, nf, nf_raw, used, tcp = [], [], [], [], [], [], []
    pts, nrm, ptime, prun, fbase, wts, angles, angle_w = [], [], [], [], [], [], [], []
    segments, seg_dicts = [], []
    rots, ufs, bsig = [], [], []
    n_in_contact = 0
    for i, log, comp, filtered, seg, geo in per_run:
        t_all.append(log.t)
        run_all.append(np.full(log.n, i))
        q_all.append(np.where(log.valid[:, None], log.q, np.nan))
        nf.append(-filtered[:, 2])
        nf_raw.append(-comp[:, 2])
        used.append(seg.used)
        tcp.append(geo.centers_base)
        n_in_contact += int(np.count_nonzero(seg.in_contact))
        keep = geo.weights > 0
        rots.append(_sensor_rotations(robot, log.q[keep]))
        ufs.append(geo.use_force[keep])
        bsig.append(offset_factors(log, bias_by_run.get(i), log.t[keep], run=i))
        pts.append(geo.points_base[keep])
        nrm.append(geo.normals_base[keep])
        ptime.append(log.t[keep])
        prun.append(np.full(int(np.count_nonzero(keep)), i))
        fbase.append(geo.force_base[keep])
        wts.append(geo.weights[keep])
        ok = keep & np.isfinite(geo.angle)
        angles.append(geo.angle[ok])
        angle_w.append(geo.weights[ok])
        for s in seg.segments:
            segments.append((float(s.t_start), float(s.t_stop), i))
            seg_dicts.append({"run": i, **s.to_dict()})
    points = np.concatenate(pts) if pts else np.zeros((0, 3))
    normals = np.concatenate(nrm) if nrm else np.zeros((0, 3))
    weights = np.concatenate(wts) if wts else np.zeros(0)
    point_time = np.concatenate(ptime)
    point_run = np.concatenate(prun)
    force_base = np.concatenate(fbase)
    point_rot = np.concatenate(rots) if rots else np.zeros((0, 3, 3))
    point_use_force = np.concatenate(ufs) if ufs else np.zeros(0, bool)
    point_bias_sigma = np.concatenate(bsig) if bsig else np.zeros((0, 5))
    n_samples = int(sum(log.n for _, log, *_ in per_run))
    n_valid = int(sum(np.count_nonzero(log.valid) for _, log, *_ in per_run))
    if points.shape[0] == 0 and n_valid == 0:
        raise FitError(
            f"no valid sample among {n_samples} samples (each is flagged invalid: "
            "NaN/Inf, beyond the sensor range or far outside the joint limits; see "
            "surfid info): nothing to fit")
    if points.shape[0] == 0:
        fmax = max((float(np.nanmax(s.normal_force)) for *_, s, _ in per_run
                    if np.any(np.isfinite(s.normal_force))), default=math.nan)
        raise FitError(
            f"no contact found in {n_samples} samples (largest filtered normal force "
            f"{fmax:.2f} N; contact starts at {seg_params.enter_force:g} N): nothing to fit")

    # thin very long sessions for the fitter
    fit_idx = np.arange(points.shape[0])
    if points.shape[0] > opts.max_points:
        fit_idx = np.unique(np.linspace(0, points.shape[0] - 1, opts.max_points).round().astype(int))
        col.add("info", "fit", f"{points.shape[0]} contact points thinned evenly to "
                f"{fit_idx.size} for the fit (max_points)", count=points.shape[0] - fit_idx.size)
        points, normals, weights = points[fit_idx], normals[fit_idx], weights[fit_idx]
        point_time, point_run, force_base = point_time[fit_idx], point_run[fit_idx], force_base[fit_idx]
        point_rot, point_use_force = point_rot[fit_idx], point_use_force[fit_idx]
        point_bias_sigma = point_bias_sigma[fit_idx]

    step("fit")
    t5 = time.perf_counter()
    stops: list = []
    # contact points are a time series with correlated errors (in this order:
    # run by run, in time): the normals' consistency test uses their effective
    # sample size, as the covariance inflation below does
    with correlated_order():
        fits = extract_surfaces(points, normals, distance_threshold=opts.distance_threshold,
                                angle_threshold=opts.angle_threshold, kinds=list(kinds),
                                min_inliers=opts.min_inliers, max_surfaces=opts.max_surfaces,
                                rng=seed, weights=weights,
                                flatness_tolerance=opts.flatness_tolerance,
                                flatness_relative=opts.flatness_relative,
                                max_radius=opts.max_radius, notes=stops)
        for note in stops:
            col.add("warning" if note.reason == "refine_failed" else "info", "fit",
                    note.message, count=note.n_unassigned)
        extras = (force_base, point_rot, point_use_force, point_bias_sigma, robot)
        fits = reselect_models(list(fits), points, normals, weights, point_time, point_run,
                               kinds, opts, seed, col, extras)
        fits = merge_patches(fits, points, normals, weights, opts, col)
    inflated = [inflate_for_correlation(f, points, normals, point_time, point_run, weights)
                for f in fits]
    fits = [f for f, _ in inflated]
    fits = [add_offset_covariance(f, points, normals, weights, force_base, point_rot,
                                 point_use_force, point_bias_sigma, robot, opts) for f in fits]
    inflation = tuple(tau for _, tau in inflated)
    fits = [_recheck_normals(k, f, g, tau, points, normals, weights, opts, col)
            for k, (f, (g, tau)) in enumerate(zip(fits, inflated, strict=True))]
    fits = [with_flatness(f, points) for f in fits]  # over the final inliers
    col.timing["fit"] = time.perf_counter() - t5
    assigned = np.zeros(points.shape[0], bool)
    for f in fits:
        assigned |= np.asarray(f.inliers, bool)
    n_left = int(np.count_nonzero(~assigned))
    if not fits:
        col.add("warning", "fit", f"no surface identified among {points.shape[0]} contact points "
                f"(kinds {', '.join(kinds)}, at least {opts.min_inliers} inliers within "
                f"{opts.distance_threshold * 1e3:g} mm and {math.degrees(opts.angle_threshold):g}°)")
    elif n_left:
        col.add("info", "fit", f"{n_left} of {points.shape[0]} contact points belong to no "
                "identified surface (outliers, edges or too small patches)", count=n_left)
    for k, f in enumerate(fits):
        width = line_width(points[np.asarray(f.inliers, bool)])
        if f.kind == "plane" and width < LINE_WIDTH:
            col.add("warning", "fit", f"surface {k} (plane): its points lie along one line "
                    f"({width * 1e3:.1f} mm wide), so the curvature across the line is not "
                    "observed: a cylinder whose axis runs along the line (a post probed "
                    "along its axis) looks the same; probe across it to tell")
        if f.poorly_determined:
            col.add("warning", "fit", f"surface {k} ({f.kind}): the probed region fixes "
                    f"{', '.join(f.poorly_determined)} poorly (see stderr)")
        check = getattr(f, "normals_check", None)
        if check is not None and check.flagged:
            # the move in units of the stated stderr (after the inflation for
            # correlated residuals and the sensor offset) puts it in proportion
            moved = max((abs(v) / f.stderr[name] for name, v in check.shift.items()
                         if f.stderr.get(name, 0.0) > 0.0), default=0.0)
            col.add("warning", "fit",
                    f"surface {k} ({f.kind}): {check.describe()}; the largest move is "
                    f"{moved:.2g} of the stated stderr (friction left in the force normals, a "
                    "bending tool or a biased normal estimator; docs/fitting.md)",
                    count=f.n_inliers)

    tcp_all = np.concatenate(tcp)
    data = FitData(
        t=np.concatenate(t_all), run=np.concatenate(run_all), q=np.concatenate(q_all),
        normal_force=np.concatenate(nf), raw_normal_force=np.concatenate(nf_raw),
        used=np.concatenate(used), tcp_base=tcp_all, points_base=points, normals_base=normals,
        point_time=point_time, point_run=point_run, force_base=force_base, weights=weights,
        fits=tuple(fits), stderr_inflation=inflation, segments=tuple(segments),
        thresholds={"enter_force_N": seg_params.enter_force, "exit_force_N": seg_params.exit_force},
        robot=robot,
    )
    ang = np.concatenate(angles) if angles else np.zeros(0)
    aw = np.concatenate(angle_w) if angle_w else np.zeros(0)
    disagreement = None
    if ang.size:
        disagreement = {"median": float(np.median(ang)), "p95": float(np.percentile(ang, 95)),
                        "max": float(ang.max()), "mean_weighted": float(np.average(ang, weights=aw))}
    geo_summaries = [{"run": i, **geo.to_dict()} for i, *_, geo in per_run]
    fraction_force = [g.get("fraction_force") for g in geo_summaries]
    contact = {
        "segments": [[a, b] for a, b, _ in segments],
        "segment_runs": [r for *_, r in segments],
        "n_samples": n_samples,
        "n_in_contact": n_in_contact,
        "n_used": int(data.used.sum()),
        "n_points": int(points.shape[0]),
        "n_points_unassigned": n_left,
        "thresholds": seg_params.to_dict(),
        "segment_details": seg_dicts,
        "normals": {
            "estimator": opts.estimator,
            "description": {
                "auto": "per sample: friction-corrected force direction where it is "
                        "trustworthy, tool axis elsewhere",
                "tool": "tool axis -z_S",
                "force": "friction-corrected contact-force direction",
            }.get(opts.estimator, ""),
            "fraction_force": fraction_force,
            "disagreement_rad": disagreement,
            "per_run": geo_summaries,
        },
    }
    if disagreement and disagreement["p95"] > math.radians(20.0):
        col.add("warning", "geometry", "the tool-axis and force-direction normals disagree by "
                f"more than {math.degrees(disagreement['p95']):.1f}° for 5 % of the points "
                "(friction, cable drag, edges or a compensation error)")
    wrench = {"cutoff_hz": cutoff, "bias": bias_info,
              "payload_model": "robot description"}
    return data, contact, wrench


def _recheck_normals(k: int, fit, inflated, tau: float, points, normals, weights,
                     opts: FitOptions, col: _Collector):
    """A fit whose normals failed the consistency test, tested again allowing for
    the sensor offset's modelled uncertainty (``fit.covariance - inflated.covariance``).

    The offset turns every force normal and moves the points together, which
    opens a gap between the points-only and the normals-only solutions that is
    no inconsistency (:func:`surfid.fit.consistency.recheck_with_systematic`).
    If the normals agree within it, the uncorrected fit is restored (its
    covariance inflated as the others' and the offset's added) and an info
    note says so; otherwise the corrected fit stays.
    """
    import dataclasses

    from surfid.fit import refine
    from surfid.fit.consistency import recheck_with_systematic

    check = getattr(fit, "normals_check", None)
    if check is None or not check.flagged:
        return fit
    cov_sys = np.asarray(fit.covariance) - np.asarray(inflated.covariance)
    if not np.all(np.isfinite(cov_sys)) or not np.any(cov_sys):
        return fit
    inl = np.flatnonzero(np.asarray(fit.inliers, bool))
    x, n, w = points[inl], normals[inl], weights[inl]
    try:
        plain = refine(x, n, fit.model, distance_threshold=opts.distance_threshold,
                       angle_threshold=opts.angle_threshold, weights=w, reclassify=False,
                       check_normals=False)
    except FitError:
        return fit
    again = recheck_with_systematic(plain.model, x, n, w, plain.sigma_d, plain.sigma_n,
                                    cov_sys, tau=check.tau, alpha=check.alpha)
    if again.flagged:
        return fit
    cov = np.asarray(plain.covariance) * tau + cov_sys
    stderr = {name: float(math.sqrt(max(cov[j, j], 0.0)))
              for j, name in enumerate(plain.param_names)}
    col.add("info", "fit", f"surface {k} ({fit.kind}): the normals disagree with the points "
            f"at the noise level (χ² = {check.statistic:.1f} on {check.dof} dof) but agree "
            f"within the sensor offset's modelled uncertainty (χ² = {again.statistic:.1f}, "
            f"p = {again.p_value:.2g}): they are used at full weight", count=fit.n_inliers)
    return dataclasses.replace(plain, inliers=np.asarray(fit.inliers, bool),
                               n_inliers=fit.n_inliers, covariance=cov, stderr=stderr,
                               normals_check=again)


def _sensor_rotations(robot, q) -> np.ndarray:
    """Sensor-to-base rotations (m, 3, 3) at joint angles q (m, 6)."""
    from surfid.robot.kinematics import forward_kinematics

    q = np.asarray(q, float)
    if q.shape[0] == 0:
        return np.zeros((0, 3, 3))
    return np.asarray(forward_kinematics(robot, q, "sensor"))[:, :3, :3]


def _free_noise(comp: np.ndarray, free) -> np.ndarray | None:
    """Robust per-sample noise [N] of the compensated force in free air, per axis."""
    if free is None:
        return None
    f = np.asarray(comp)[np.asarray(free, bool), :3]
    f = f[np.isfinite(f).all(axis=1)]
    if f.shape[0] < 10:
        return None
    return 1.4826 * np.median(np.abs(f - np.median(f, axis=0)), axis=0)


BIAS_EXTRAPOLATION_WARN = 5.0
"""Contact time [s] before the first or after the last free-air bias knot above
which the report warns that the bias is extrapolated."""


def _check_bias_extrapolation(robot, bias, seg, col: _Collector, run) -> None:
    """Warn when contacts lie far outside the free-air knots of the bias drift."""
    t_first, t_last = float(bias.knot_times[0]), float(bias.knot_times[-1])
    before = max(0.0, max(t_first - s.t_start for s in seg.segments))
    after = max(0.0, max(s.t_stop - t_last for s in seg.segments))
    worst = max(before, after)
    if worst <= BIAS_EXTRAPOLATION_WARN:
        return
    drift = float(np.max(np.abs(bias.drift_force)))
    where = "after the last" if after >= before else "before the first"
    col.add("warning", "wrench",
            f"the sensor bias is extrapolated (held constant) over {worst:.1f} s of contact "
            f"{where} free-air stretch (drift seen in free air: {drift:.2f} N max-min); any "
            "drift there shifts the contact points along the tool axis by "
            f"{1e3 / robot.tool.spring_constant:.1f} mm per N: add free-air pauses between "
            "contacts", run=run)


def _started(logs: Sequence[ProbeLog]) -> str | None:
    """When the log was recorded, as its header says (``started``, ``start`` or ``date``)."""
    for log in logs:
        for key in ("started", "start", "date"):
            value = log.meta.get(key)
            if value:
                return str(value)
    return None


def _source_date_epoch() -> int | None:
    """``$SOURCE_DATE_EPOCH`` [s] if set (reproducible outputs), else None."""
    text = os.environ.get("SOURCE_DATE_EPOCH")
    if text is None or text == "":
        return None
    try:
        return int(text)
    except ValueError:
        raise PipelineError(f"SOURCE_DATE_EPOCH: expected whole seconds since 1970-01-01 UTC, "
                            f"got {text!r}") from None


def _created_utc() -> str:
    """The report's creation time: now, or ``$SOURCE_DATE_EPOCH`` when set."""
    epoch = _source_date_epoch()
    when = datetime.now(UTC) if epoch is None else datetime.fromtimestamp(epoch, UTC)
    return when.isoformat(timespec="seconds")


def _timings(col: _Collector) -> dict[str, float]:
    """Step timings [s] for the report; none when ``$SOURCE_DATE_EPOCH`` asks for
    reproducible outputs (they are the only other thing that changes run to run)."""
    if _source_date_epoch() is not None:
        return {}
    return {k: round(v, 4) for k, v in col.timing.items()}


def _payload_dict(robot) -> dict[str, Any]:
    p = robot.payload
    return {"mass_kg": float(p.mass), "cog_m": [float(x) for x in p.cog],
            "gravity_m_s2": float(p.gravity), "frame": "sensor",
            "source": f"robot description {robot.name} ({robot.source})"}


def _robot_dict(robot) -> dict[str, Any]:
    from surfid.robot.describe import robot_to_dict

    d = {"name": robot.name, "source": str(robot.source),
         "placeholders": list(robot.placeholders), "description": robot_to_dict(robot)}
    if robot.toml_text:
        d["toml_sha256"] = hashlib.sha256(robot.toml_text.encode("utf-8")).hexdigest()
    return d


def _prepare_outdir(outdir: Path, overwrite: bool, inputs: Sequence[str | os.PathLike[str]]
                    ) -> None:
    """Refuse, before any work, an output folder that cannot or must not be written.

    Nothing is created here: the missing parents are made only when the
    outputs are written, and removed again if that fails.
    """
    from surfid._files import check_output_path, guard_outputs

    check_output_path(outdir, folder=True)
    guard_outputs([outdir], inputs, folder=True)
    if outdir.is_dir() and any(outdir.iterdir()) and not overwrite:
        raise PipelineError(f"{outdir}: exists and is not empty (use --overwrite to replace it)")


def _make_tmpdir(outdir: Path) -> Path:
    """A new hidden folder beside the output (``surfid._files.make_temp_dir``)."""
    from surfid._files import make_temp_dir

    return make_temp_dir(outdir)


def _move_into_place(tmp: Path, outdir: Path) -> None:
    """Replace ``outdir`` by ``tmp`` (both in the same parent folder)."""
    from surfid._files import output_error, replace_dir

    try:
        replace_dir(tmp, outdir)
    except OSError as err:
        raise output_error(err, outdir, "cannot move the outputs into place") from err


def identify(
    input_path: str | os.PathLike[str],
    *,
    robot,
    kinds: Sequence[str] = KINDS,
    nominal: str | os.PathLike[str] | None = None,
    seed: int = 0,
    progress: Progress | None = None,
    format: str | None = None,
    options: FitOptions | None = None,
    read_options=None,
    logs: Sequence[ProbeLog] | None = None,
    _collector: _Collector | None = None,
) -> FitReport:
    """Steps 1–6 of :func:`run_fit` without writing anything.

    Parameters are those of :func:`run_fit`. The returned report has no
    ``outputs`` and its ``outdir`` is None; ``report["warnings"]`` holds
    every note gathered.
    """
    from surfid import __version__
    from surfid.report.schema import SCHEMA_VERSION, json_safe, surface_entry

    opts = (options or FitOptions()).with_floor_from(robot)
    input_path = Path(input_path)
    col = _Collector() if _collector is None else _collector
    started = time.perf_counter()

    def step(name: str) -> None:
        if progress is not None:
            progress(name, STEPS.index(name), len(STEPS))

    nominals = None
    if nominal is not None:
        from surfid.cell.frames import load_nominal
        from surfid.io import check_input

        check_input(nominal)  # a named pipe would block
        nominals = load_nominal(nominal, robot=robot)

    step("read")
    t0 = time.perf_counter()
    if logs is None:
        logs, fmt = _read(input_path, robot, format, col, read_options)
    else:
        logs = list(logs)
        if not logs:
            raise PipelineError(f"{input_path}: no run given")
        fmt = format or logs[0].format
    col.timing["read"] = time.perf_counter() - t0
    try:
        data, contact, wrench = analyse_logs(logs, robot, kinds=kinds, seed=seed,
                                             options=opts, progress=progress, collector=col)
    except SurfidError as err:  # "no contact found ...": say in which input
        raise name_input(err, input_path) from None

    # surfaces, nominal comparison
    from surfid.cell.frames import compare_to_nominal, match_nominal

    surfaces = []
    used_nominal: set[str] = set()
    for k, fit in enumerate(data.fits):
        pts = data.inlier_points(k)
        nom_entry = None
        name = f"{fit.kind}_{k}"
        if nominals is not None:
            match = match_nominal(fit.model, pts.mean(axis=0), nominals)
            if match is None:
                col.add("warning", "nominal", f"surface {k} ({fit.kind}): no nominal {fit.kind} "
                        "to compare with")
            else:
                nom_entry = compare_to_nominal(fit.model, pts, match)
                if match.name in used_nominal:
                    col.add("warning", "nominal", f"surface {k} ({fit.kind}) matches nominal "
                            f"{match.name!r}, already matched by another surface")
                else:
                    name = match.name
                used_nominal.add(match.name)
                if nom_entry.get("normal_flipped"):
                    col.add("warning", "nominal", f"nominal {match.name!r}: its normal points "
                            "into the material; compared with the flipped normal")
        entry = surface_entry(fit, data.points_base, data.normals_base, index=k,
                              name=name, nominal=nom_entry, source=str(input_path))
        entry["stderr_inflation"] = float(data.stderr_inflation[k])
        surfaces.append(entry)
    nominal_section = None
    if nominals is not None:
        missing = [n.name for n in nominals if n.name not in used_nominal]
        for m in missing:
            col.add("warning", "nominal", f"nominal surface {m!r} was not identified in the data")
        nominal_section = {"path": str(nominal), "surfaces": [n.name for n in nominals],
                           "unmatched": missing}

    first = logs[0]
    report: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "surfid_version": __version__,
        "created_utc": _created_utc(),
        "input": {
            "path": str(input_path),
            "sha256": _sha256(input_path),
            "format": fmt,
            "size_bytes": input_path.stat().st_size if input_path.is_file() else 0,
            "source": first.source,
            "source_sha256": first.source_sha256,
            "started": _started(logs),
            "runs": [{"run": i, "n_samples": log.n, "t_start_s": float(log.t[0]) if log.n else None,
                      "t_end_s": float(log.t[-1]) if log.n else None, "format": log.format,
                      "robot": log.robot} for i, log in enumerate(logs)],
        },
        "robot": _robot_dict(robot),
        "payload": _payload_dict(robot),
        "settings": {"kinds": list(kinds), "seed": seed, **opts.to_dict()},
        "wrench": wrench,
        "contact": contact,
        "surfaces": surfaces,
        "nominal": nominal_section,
        "warnings": [],
        "outputs": [],
        "timing_s": {},
    }

    report["warnings"] = list(col.notes)
    col.timing["identify"] = time.perf_counter() - started
    report["timing_s"] = _timings(col)
    return FitReport(report=json_safe(report), outdir=None, files=(), fits=data.fits, data=data)


def run_fit(
    input_path: str | os.PathLike[str],
    outdir: str | os.PathLike[str],
    *,
    robot,
    kinds: Sequence[str] = KINDS,
    nominal: str | os.PathLike[str] | None = None,
    seed: int = 0,
    progress: Progress | None = None,
    format: str | None = None,
    overwrite: bool = False,
    options: FitOptions | None = None,
    read_options=None,
    logs: Sequence[ProbeLog] | None = None,
) -> FitReport:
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
    from surfid._files import input_paths, make_parents, remove_created
    from surfid.report.schema import json_safe

    opts = (options or FitOptions()).with_floor_from(robot)
    given_outdir = Path(outdir)
    outdir = Path(os.path.abspath(outdir))
    input_path = Path(input_path)
    started = time.perf_counter()
    _prepare_outdir(outdir, overwrite,
                    input_paths(input_path, nominal, getattr(robot, "source", None)))
    col = _Collector()
    result = identify(input_path, robot=robot, kinds=kinds, nominal=nominal, seed=seed,
                      progress=progress, format=format, options=opts,
                      read_options=read_options, logs=logs, _collector=col)
    report = dict(result.report)
    data = result.data
    if progress is not None:
        progress("outputs", STEPS.index("outputs"), len(STEPS))
    created = make_parents(outdir)  # undone below if anything fails
    try:
        tmp = _make_tmpdir(outdir)
        try:
            files = _write_outputs(tmp, report, data, opts, col, robot, input_path)
            report["warnings"] = col.notes
            report["outputs"] = sorted(p.name for p in files) + ["report.json"]
            col.timing["total"] = time.perf_counter() - started
            report["timing_s"] = _timings(col)
            report = json_safe(report)
            import json

            (tmp / "report.json").write_text(
                json.dumps(report, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
            _move_into_place(tmp, outdir)
        except BaseException as err:
            shutil.rmtree(tmp, ignore_errors=True)
            if isinstance(err, OSError):
                from surfid._files import output_error

                raise output_error(err, outdir) from err
            raise
    except BaseException:
        remove_created(created)
        raise
    outdir = given_outdir
    written = tuple(sorted(outdir / name for name in report["outputs"]))
    return FitReport(report=report, outdir=outdir, files=written,
                     fits=data.fits, data=data)


def _write_outputs(tmp: Path, report: dict, data, opts: FitOptions, col: _Collector,
                   robot, input_path: Path) -> list[Path]:
    files: list[Path] = []
    t0 = time.perf_counter()
    if opts.write_mesh:
        from surfid.report.mesh import write_contacts, write_surfaces

        files += write_surfaces(tmp, data, report)
        contact_files, skipped = write_contacts(tmp, data)
        files += contact_files
        for s in skipped:
            col.add("info", "outputs", s)
    t1 = time.perf_counter()
    if opts.write_mcap:
        from surfid.report.scene_mcap import write_scene

        files.append(write_scene(tmp / "scene.mcap", report, data))
    t2 = time.perf_counter()
    if opts.write_cell and data.fits:
        from surfid.cell.files import cell_toml, rapid_module, ros2_static_yaml
        from surfid.cell.frames import frames_from_report

        frames = frames_from_report(report, source=str(input_path))
        payload = dict(report["payload"])
        payload["sensor2flange"] = robot.sensor.sensor2flange().tolist()
        (tmp / "cell.toml").write_text(cell_toml(frames, robot=robot.name, payload=report["payload"],
                                                 sources=[str(input_path)]), encoding="utf-8")
        (tmp / "cell.mod").write_text(rapid_module(frames, payload=payload,
                                                   sources=[str(input_path)]), encoding="utf-8")
        (tmp / "cell_tf.yaml").write_text(ros2_static_yaml(frames), encoding="utf-8")
        files += [tmp / "cell.toml", tmp / "cell.mod", tmp / "cell_tf.yaml"]
    t3 = time.perf_counter()
    if opts.write_html:
        from surfid.report.html import write_html

        # the page shows the warnings gathered so far (all steps but its own)
        report["warnings"] = col.notes
        files.append(write_html(tmp / "report.html", report, data))
    t4 = time.perf_counter()
    col.timing.update(meshes=t1 - t0, mcap=t2 - t1, cell=t3 - t2, html=t4 - t3)
    return files
