"""The ``surfid fit`` pipeline: from a probing log to identified surfaces and outputs.

:func:`run_fit` chains the library steps, run by run:

1. read: any lab log (:func:`surfid.io.read_log`, format detected) or a
   session file, one :class:`~surfid.session.ProbeLog` per run;
2. wrench: the slow sensor-bias drift is estimated in free air and removed
   (:func:`surfid.calibration.remove_bias_drift`), then gravity is compensated
   (:func:`surfid.wrench.compensate_gravity`);
3. filter: zero-phase low-pass of the contact wrench
   (:func:`surfid.filtering.lowpass_wrench`);
4. segment: contacts by hysteresis on the normal force
   (:func:`surfid.contact.segment_contacts`);
5. geometry: contact points, outward normals and weights
   (:func:`surfid.contact.contact_geometry`);
6. fit: sequential extraction of planes, cylinders and spheres with model
   selection (:func:`surfid.fit.extract_surfaces`), then the comparison with
   the nominal placement if given (:mod:`surfid.workcell`);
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
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from surfid.errors import FitError, PipelineError
from surfid.geometry import KINDS
from surfid.session import Note, ProbeLog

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
        Wrench low-pass cut-off [Hz]; None: :data:`surfid.filtering.DEFAULT_CUTOFF_HZ`.
    remove_bias : bool
        Estimate and remove the sensor-bias drift in free air.
    estimator : {"auto", "tool", "force"}
        Normal estimator (:func:`surfid.contact.contact_geometry`).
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
    write_mesh, write_html, write_mcap, write_cell : bool
        Which optional outputs to write.
    """

    cutoff_hz: float | None = None
    remove_bias: bool = True
    estimator: str = "auto"
    distance_threshold: float = 4e-3
    angle_threshold: float = math.radians(25.0)
    min_inliers: int = 50
    max_surfaces: int = 10
    max_points: int = 20000
    enter_force: float | None = None
    exit_force: float | None = None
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
            "distance_threshold_m": self.distance_threshold,
            "angle_threshold_rad": self.angle_threshold,
            "min_inliers": self.min_inliers,
            "max_surfaces": self.max_surfaces,
            "max_points": self.max_points,
            "enter_force_N": self.enter_force,
            "exit_force_N": self.exit_force,
        }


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
    if not path.is_file():
        return ""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _read(input_path: Path, robot, fmt: str | None, col: _Collector) -> tuple[list[ProbeLog], str]:
    from surfid.io import detect_format, read_log

    name = fmt or detect_format(input_path)
    logs = read_log(input_path, robot, format=name)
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
    """
    from surfid.calibration import remove_bias_drift
    from surfid.contact import SegmentParams, contact_geometry, segment_contacts
    from surfid.errors import CalibrationError
    from surfid.filtering import DEFAULT_CUTOFF_HZ, lowpass_wrench
    from surfid.fit import extract_surfaces
    from surfid.report import FitData
    from surfid.wrench import compensate_gravity

    opts = options or FitOptions()
    col = collector or _Collector()
    unknown = [k for k in kinds if k not in KINDS]
    if unknown or not kinds:
        raise PipelineError(f"kinds: expected a non-empty subset of {', '.join(KINDS)}, "
                            f"got {', '.join(kinds) or 'nothing'}")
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
            col.add("invalid", "read", f"{n_invalid} invalid samples (NaN/Inf) left out",
                    count=n_invalid, run=run)
        t0 = time.perf_counter()
        valid = np.asarray(log.valid, bool)
        bias = None
        free = None
        if opts.remove_bias:
            free = _free_air(robot, log, cutoff, seg_params)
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
                               mask=seg.used, estimator=opts.estimator)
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
        bsig.append(_bias_terms(log, bias_by_run.get(i), log.t[keep]))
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
    fits = extract_surfaces(points, normals, distance_threshold=opts.distance_threshold,
                            angle_threshold=opts.angle_threshold, kinds=list(kinds),
                            min_inliers=opts.min_inliers, max_surfaces=opts.max_surfaces,
                            rng=seed, weights=weights)
    extras = (force_base, point_rot, point_use_force, point_bias_sigma, robot)
    fits = _reselect(list(fits), points, normals, weights, point_time, point_run, kinds, opts,
                     seed, col, extras)
    fits = _merge_compatible(fits, points, normals, weights, opts, col)
    inflated = [_inflate(f, points, normals, point_time, point_run) for f in fits]
    fits = [f for f, _ in inflated]
    fits = [_add_bias_covariance(f, points, normals, weights, force_base, point_rot,
                                 point_use_force, point_bias_sigma, robot, opts) for f in fits]
    inflation = tuple(tau for _, tau in inflated)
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
        width = _line_width(points[np.asarray(f.inliers, bool)])
        if f.kind == "plane" and width < LINE_WIDTH:
            col.add("warning", "fit", f"surface {k} (plane): its points lie along one line "
                    f"({width * 1e3:.1f} mm wide), so the curvature across the line is not "
                    "observed: a cylinder whose axis runs along the line (a post probed "
                    "along its axis) looks the same; probe across it to tell")
        if f.poorly_determined:
            col.add("warning", "fit", f"surface {k} ({f.kind}): the probed region fixes "
                    f"{', '.join(f.poorly_determined)} poorly (see stderr)")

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


BIAS_DRIFT_RATE = 0.04
"""Prior random-walk density [N/sqrt(s)] of the sensor-offset drift between and
beyond the free-air knots (0.16 N after 16 s, 0.25 N after 40 s): a rough
JR3 temperature drift (0.5 N over a few minutes, as the simulator's default
process would give without its thermal lag). Each run's own knots refine it
(:func:`surfid.calibration.bias.estimate_drift_rate`; the prior weighs as
:data:`BIAS_PRIOR_KNOTS` interior knots). The offset in contact is not
observable, so its uncertainty enters the reported standard errors
(:func:`_add_bias_covariance`)."""

BIAS_PRIOR_KNOTS = 2.0
"""Weight of :data:`BIAS_DRIFT_RATE` against a run's own knots, in knots."""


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


def _bias_terms(log: ProbeLog, entry, t: np.ndarray) -> np.ndarray:
    """Knot noise [N] per force axis of S, the age [s] of the offset estimate at t
    and the squared drift rate [N²/s] of the run.

    Returns shape (n, 5): the standard uncertainty of the offset at the knots
    (:data:`~surfid.calibration.bias.KNOT_NOISE_FACTOR` sigma / sqrt(samples
    per knot), the noise of a trimmed mean); the drift "age": the time to the
    nearest knot (a Brownian-bridge equivalent ``d1 d2 / (d1 + d2)`` between
    two knots); and the random-walk rate squared, estimated from how well the
    run's knots predict each other with :data:`BIAS_DRIFT_RATE` as the prior
    (:func:`~surfid.calibration.bias.estimate_drift_rate`). Without an
    estimate, no knot noise, the age is the time since the start of the run
    (the sensor was zeroed at the reset pose before it) and the rate the prior.
    """
    from surfid.calibration.bias import KNOT_NOISE_FACTOR, estimate_drift_rate

    t = np.asarray(t, float)
    bias, noise = entry if entry is not None else (None, None)
    out = np.zeros((t.size, 5))
    out[:, 4] = BIAS_DRIFT_RATE**2
    if bias is None:
        out[:, 3] = np.maximum(t - float(np.nanmin(log.t)), 0.0)
        return out
    kt = np.asarray(bias.knot_times, float)
    per_knot = max(bias.n_free / max(kt.size, 1), 1.0)
    noise = np.zeros(3) if noise is None else np.asarray(noise, float)
    knot_sigma = KNOT_NOISE_FACTOR * noise / math.sqrt(per_knot)
    out[:, :3] = knot_sigma
    rate = estimate_drift_rate(kt, np.asarray(bias.knots, float)[:, :3], knot_sigma,
                               prior=BIAS_DRIFT_RATE, prior_knots=BIAS_PRIOR_KNOTS)
    out[:, 4] = rate**2
    pos = np.searchsorted(kt, t)
    before = np.where(pos > 0, t - kt[np.maximum(pos - 1, 0)], np.inf)
    after = np.where(pos < kt.size, kt[np.minimum(pos, kt.size - 1)] - t, np.inf)
    inside = np.isfinite(before) & np.isfinite(after)
    with np.errstate(invalid="ignore", divide="ignore"):
        bridge = np.where(inside, before * after / np.maximum(before + after, 1e-12), 0.0)
    out[:, 3] = np.maximum(np.where(inside, bridge, np.minimum(before, after)), 0.0)
    return out


def _bias_sigma(log: ProbeLog, entry, t: np.ndarray) -> np.ndarray:
    """Standard uncertainty [N] of the sensor offset (force axes of S) at times t:
    the knot noise and a random walk of the run's drift rate over the age
    (:func:`_bias_terms`)."""
    terms = _bias_terms(log, entry, t)
    return np.sqrt(terms[:, :3] ** 2 + terms[:, 4:5] * terms[:, 3:4])


BIAS_BLOCKS = 6
"""Blocks of the random-walk drift in :func:`_bias_covariance` (by age quantiles)."""


def _bias_covariance(model, frame, sigma_d, sigma_n, x, n, w, f, rot, use_force, terms,
                     robot, opts: FitOptions) -> np.ndarray | None:
    """Covariance of a model's local parameters due to the sensor-offset uncertainty.

    The offset error of a sample is the knot error (common to all samples)
    plus the drift since the knot, a random walk in the age of the estimate:
    modelled as independent increments over :data:`BIAS_BLOCKS` age blocks,
    each shared by all samples older than the block's start. Along z_S it
    changes the spring compression (1 N is 2.9 mm along the tool axis: plane
    offset, radius); across it turns every force-direction normal by
    ``b / |F|``, and a drift between two raster lines turns them differently,
    which reads as curvature. The sensitivity of the local parameters to each
    (axis, block) perturbation comes from refitting perturbed points and
    normals (finite differences). None if it cannot be computed.
    """
    from surfid.fit import refine
    from surfid.fit.local import local_parameters

    if x.shape[0] < 10:
        return None
    k = robot.tool.spring_constant
    tip = robot.tool.tip_radius
    q = float(np.average(terms[:, 4], weights=w)) if terms.shape[1] > 4 else BIAS_DRIFT_RATE**2
    frame = np.asarray(frame)

    def solve(xx, nn):
        g = refine(xx, nn, model, distance_threshold=opts.distance_threshold * 10,
                   angle_threshold=min(opts.angle_threshold * 3, math.radians(80)),
                   sigma_d=sigma_d, sigma_n=sigma_n, weights=w, reclassify=False)
        return local_parameters(g.model, frame)

    try:
        base = solve(x, n)
    except FitError:
        return None
    fnorm = np.maximum(np.linalg.norm(f, axis=1), 1e-6)
    age = terms[:, 3]
    sig_knot = np.sqrt(np.average(terms[:, :3] ** 2, axis=0, weights=w))
    edges = np.unique(np.concatenate([[0.0], np.quantile(age, np.linspace(0, 1, BIAS_BLOCKS + 1))]))
    # (selection of samples, variance) of each perturbation
    parts = [(np.ones(x.shape[0], bool), sig_knot)]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        if hi > lo:
            parts.append((age > lo, np.full(3, q * (hi - lo)) ** 0.5))
    delta = 0.05  # [N]
    cov = np.zeros((base.size, base.size))
    for sel, sig in parts:
        for c in range(3):
            if sig[c] <= 0 or not sel.any():
                continue
            e = rot[:, :, c] * delta * sel[:, None]  # offset on axis c of S, base axes
            dn = (e - np.einsum("ij,ij->i", e, n)[:, None] * n) / fnorm[:, None]
            dn[~use_force] = 0.0
            # an offset +delta on Fz_S lowers the normal force -Fz by delta: less
            # compression, the ball centre further along +z_S (into the surface)
            dp = (delta * sel * rot[:, c, 2] / k)[:, None] * rot[:, :, 2] - tip * dn
            try:
                th = solve(x + dp, n + dn)
            except FitError:
                continue
            jac = (th - base) / delta
            cov += sig[c] ** 2 * np.outer(jac, jac)
    return cov


def _add_bias_covariance(fit, points, normals, weights, force_base, rot, use_force,
                         terms, robot, opts: FitOptions):
    """Add the sensor-offset uncertainty (:func:`_bias_covariance`) to a fit.

    An offset error is invisible in the residuals, so neither the fitter's
    covariance nor the autocorrelation inflation sees it.
    """
    import dataclasses

    inl = np.flatnonzero(np.asarray(fit.inliers, bool))
    if inl.size < 10 or terms.shape[0] != points.shape[0]:
        return fit
    cov_sys = _bias_covariance(fit.model, fit.frame, fit.sigma_d, fit.sigma_n, points[inl],
                               normals[inl], weights[inl], force_base[inl], rot[inl],
                               use_force[inl], terms[inl], robot, opts)
    if cov_sys is None or not np.all(np.isfinite(cov_sys)):
        return fit
    cov = np.asarray(fit.covariance) + cov_sys
    stderr = {name: float(math.sqrt(max(cov[j, j], 0.0)))
              for j, name in enumerate(fit.param_names)}
    return dataclasses.replace(fit, covariance=cov, stderr=stderr)


def _time_ordered_tau(fit, x, n, t, r) -> float:
    """Autocorrelation time of a fit's residuals over points x, n in time order."""
    from surfid.fit.local import residuals

    order = np.lexsort((t, r))
    d, _ = residuals(fit.model, x[order], n[order])
    dn = n[order] - fit.model.normal_at(x[order])
    fr = np.asarray(fit.frame)
    return float(max(autocorrelation_time(d), autocorrelation_time(dn @ fr[:3, 0]),
                     autocorrelation_time(dn @ fr[:3, 1])))


def _robust_cost(model, x, n, w, sd: float, sn: float, td: float, ta: float,
                 claim=None) -> float:
    """Truncated chi-square of :func:`surfid.fit.robust_bic` (without the penalty).

    Points outside either threshold, or not in ``claim``, cost as much as a
    point at the thresholds.
    """
    from surfid.fit.local import residuals

    d, cos = residuals(model, x, n)
    inl = (np.abs(d) <= td) & (cos >= math.cos(ta))
    if claim is not None:
        inl &= claim
    chi = d * d / sd**2 + (2.0 - 2.0 * cos) / sn**2
    cap = (td / sd) ** 2 + (2.0 - 2.0 * math.cos(ta)) / sn**2
    return float(np.sum(w * np.where(inl, chi, cap)))


LINE_WIDTH = 5e-3
"""Width [m] (4 standard deviations across the main direction, in the surface)
below which a plane's points are one probing line, whose curvature across the
line is unobserved (:func:`_line_width`)."""


def _line_width(x: np.ndarray) -> float:
    """Spread [m] of points across their main direction within their best plane
    (4 times the middle singular value of the centred points / sqrt(n))."""
    x = np.asarray(x, float)
    if x.shape[0] < 3:
        return 0.0
    sv = np.linalg.svd(x - x.mean(axis=0), compute_uv=False)
    return float(4.0 * sv[1] / math.sqrt(x.shape[0]))


FIT_PARAMS = {"plane": 3, "sphere": 4, "cylinder": 5}
"""Parameter count of each kind (as ``Primitive.n_params``)."""

CURVATURE_SIGMA = 3.0
"""A cylinder or sphere is kept over a plane only if its curvature 1/R differs from
zero by more than this many standard errors, i.e. R > 3 stderr(R) (with the
stderr corrected for correlated residuals)."""


def _reselect(fits, points, normals, weights, point_time, point_run, kinds, opts: FitOptions,
              seed, col: _Collector, extras=None):
    """Re-run the model selection of each surface with the effective sample size.

    The robust BIC of :func:`surfid.fit.select_model` charges ``ln n`` per
    parameter for n independent points. Contact points are correlated along
    the path (``tau`` neighbouring points carry about one point's worth of
    information, :func:`autocorrelation_time`), so slow structured errors of a
    flat board let a cylinder or sphere of huge radius win by many ``ln n``,
    and a curved surface can swallow two planes meeting at an edge. Here every
    requested kind is fitted to the surface's inliers, and (for a curved
    surface, when planes are requested) so is a split into planes
    (:func:`surfid.fit.extract_surfaces`); each is scored as
    ``chi2 / tau + k ln(n / tau)`` with common noise levels and the lowest
    wins; a curved winner must also have a significant curvature
    (:data:`CURVATURE_SIGMA`), else the plane is kept.
    """
    import dataclasses

    from surfid.fit import extract_surfaces, fit_cylinder, fit_plane, fit_sphere

    fitters = {"plane": fit_plane, "cylinder": fit_cylinder, "sphere": fit_sphere}
    td, ta = opts.distance_threshold, opts.angle_threshold
    gen = np.random.default_rng(seed)
    out = []
    for i, f in enumerate(fits):
        idx = np.flatnonzero(np.asarray(f.inliers, bool))
        x, n, w = points[idx], normals[idx], weights[idx]
        t, r = point_time[idx], point_run[idx]
        # a kind with more parameters than f lost already with tau = 1 and loses
        # more clearly with tau > 1; only simpler kinds (and f's own) compete
        cands = [[f]]
        simpler = [k for k in dict.fromkeys(kinds) if FIT_PARAMS[k] < FIT_PARAMS[f.kind]]
        if not simpler:
            out.append(f)
            continue
        for kind in simpler:
            try:
                cands.append([fitters[kind](x, n, distance_threshold=td, angle_threshold=ta,
                                            rng=gen.spawn(1)[0], weights=w,
                                            min_inliers=min(opts.min_inliers, idx.size))])
            except FitError:
                continue
        if f.kind != "plane" and "plane" in kinds:
            try:
                parts = extract_surfaces(x, n, distance_threshold=td, angle_threshold=ta,
                                         kinds=["plane"], min_inliers=opts.min_inliers,
                                         max_surfaces=4, rng=gen.spawn(1)[0], weights=w)
            except FitError:
                parts = []
            if len(parts) >= 2:
                cands.append(parts)
        if len(cands) < 2:
            out.append(f)
            continue
        tau = _time_ordered_tau(f, x, n, t, r)
        sd = min(c.sigma_d for group in cands for c in group)
        sn = min(c.sigma_n for group in cands for c in group)
        sw = float(np.sum(w))
        scores = []
        for group in cands:
            if len(group) == 1:
                chi2 = _robust_cost(group[0].model, x, n, w, sd, sn, td, ta)
            else:  # each point costs what the part claiming it says; unclaimed: the cap
                owner = np.full(idx.size, -1)
                for k, part in enumerate(group):
                    owner[np.asarray(part.inliers, bool) & (owner < 0)] = k
                chi2 = sum(_robust_cost(part.model, x, n, w * (owner == k), sd, sn, td, ta,
                                        claim=owner == k) for k, part in enumerate(group))
                cap = (td / sd) ** 2 + (2.0 - 2.0 * math.cos(ta)) / sn**2
                chi2 += float(np.sum(w[owner < 0])) * cap
            k_params = sum(c.model.n_params for c in group)
            scores.append(chi2 / tau + k_params * math.log(max(sw / tau, 1.0)))
        order = np.argsort(scores)
        best = cands[int(order[0])]
        plane = next((g for g in cands if len(g) == 1 and g[0].kind == "plane"), None)
        if len(best) == 1 and best[0].kind != "plane" and plane is not None:
            # curvature 1/R significant only if R / stderr(R) > CURVATURE_SIGMA
            se_r = float(best[0].stderr.get("radius", math.inf)) * math.sqrt(tau)
            if extras is not None:  # and the sensor-offset uncertainty
                se_r = math.hypot(se_r, _bias_radius_stderr(best[0], idx, x, n, w, extras,
                                                            opts))
            if not best[0].model.radius > CURVATURE_SIGMA * se_r:
                best = plane
        if len(best) == 1 and best[0].kind == f.kind:
            out.append(f)
            continue
        for part in best:
            full = np.zeros(points.shape[0], bool)
            full[idx[np.asarray(part.inliers, bool)]] = True
            out.append(dataclasses.replace(part, inliers=full, n_inliers=int(full.sum())))
        what = (f"a {best[0].kind}" if len(best) == 1
                else f"{len(best)} planes (meeting at edges)")
        col.add("info", "fit", f"surface {i}: {what} explain(s) its {idx.size} points better "
                f"than the {f.kind} chosen first, once their correlation along the path is "
                f"accounted for (effective sample size n / {tau:.0f}); kept instead",
                count=idx.size)
    return out


def _bias_radius_stderr(fit, idx, x, n, w, extras, opts: FitOptions) -> float:
    """Standard error of a curved fit's radius due to the sensor offset (0 if unknown)."""
    force_base, rot, use_force, terms, robot = extras
    if terms.shape[0] <= int(idx.max(initial=0)):
        return 0.0
    sub = np.asarray(fit.inliers, bool)
    if sub.size != x.shape[0]:  # the surface's own fit: a mask over all points
        sub = sub[idx]
    j = idx[sub]
    cov = _bias_covariance(fit.model, fit.frame, fit.sigma_d, fit.sigma_n, x[sub], n[sub],
                           w[sub], force_base[j], rot[j], use_force[j], terms[j], robot, opts)
    if cov is None:
        return 0.0
    r = list(fit.param_names).index("radius")
    return float(math.sqrt(max(cov[r, r], 0.0)))


MERGE_FRACTION = 0.9
"""Fraction of a surface's inliers that must be inliers of an earlier surface of
the same kind for the two to be merged (the same object probed in patches)."""


def _merge_compatible(fits, points, normals, weights, opts: FitOptions, col: _Collector):
    """Merge later surfaces into earlier ones of the same kind that explain them.

    :func:`surfid.fit.extract_surfaces` keeps the largest spatially connected
    part of each model's inliers, so one object probed in separate patches
    (a contact lost and found again elsewhere) comes out as several surfaces
    with nearly the same parameters. A later surface is merged into an
    earlier one when at least :data:`MERGE_FRACTION` of its inliers pass the
    earlier model's inlier tests; the union is then refined.
    """
    import dataclasses

    from surfid.fit import classify, refine

    out: list = []
    for f in fits:
        inl = np.asarray(f.inliers, bool)
        target = None
        for k, g in enumerate(out):
            if g.kind != f.kind:
                continue
            ok = classify(g.model, points[inl], normals[inl], opts.distance_threshold,
                          opts.angle_threshold)
            if ok.mean() >= MERGE_FRACTION:
                target = k
                break
        if target is None:
            out.append(f)
            continue
        g = out[target]
        union = np.asarray(g.inliers, bool) | inl
        idx = np.flatnonzero(union)
        try:
            merged = refine(points[idx], normals[idx], g.model,
                            distance_threshold=opts.distance_threshold,
                            angle_threshold=opts.angle_threshold, weights=weights[idx])
        except FitError as err:
            col.add("warning", "fit", f"a second {f.kind} matching surface {target} could not be "
                    f"merged into it ({err}); kept separately")
            out.append(f)
            continue
        full = np.zeros(points.shape[0], bool)
        full[idx[np.asarray(merged.inliers, bool)]] = True
        out[target] = dataclasses.replace(merged, inliers=full, n_inliers=int(full.sum()))
        col.add("info", "fit", f"{f.n_inliers} points of a second {f.kind} patch merged into "
                f"surface {target}: the same {f.kind} probed in separate patches",
                count=f.n_inliers)
    return out


def autocorrelation_time(r: np.ndarray, max_lag: int | None = None) -> float:
    """Integrated autocorrelation time ``1 + 2 Σ ρ_k`` of a series (>= 1).

    The sum runs over lags ``k >= 1`` until the first non-positive
    autocorrelation (Geyer's initial positive sequence, simplified) or
    ``max_lag`` (default n / 10). The variance of a mean of n correlated
    values is that of n / tau independent ones.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> round(autocorrelation_time(rng.normal(size=20000)), 1)
    1.0
    >>> x = np.repeat(rng.normal(size=2000), 10)  # blocks of 10 equal values
    >>> 8 < autocorrelation_time(x) < 12
    True
    """
    x = np.asarray(r, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = x.size
    if n < 8:
        return 1.0
    x = x - x.mean()
    var = float(x @ x)
    if var <= 0.0:
        return 1.0
    m = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(x, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:n] / var
    k_max = max(1, n // 10) if max_lag is None else int(max_lag)
    tau = 1.0
    for k in range(1, min(k_max, n - 1) + 1):
        if acf[k] <= 0.0:
            break
        tau += 2.0 * float(acf[k])
    return max(tau, 1.0)


def _inflate(fit, points, normals, point_time, point_run):
    """Scale a fit's covariance by the autocorrelation time of its residuals.

    The fitter treats points as independent; contact points of a filtered,
    controlled contact are not (neighbouring samples share the filtered
    noise and the controller's slow errors). The residuals (distance and the
    two tangential normal components, in time order within each run) give
    the integrated autocorrelation time tau, the largest of the three scales
    the covariance (standard errors by sqrt(tau)). Recorded in the report as
    ``stderr_inflation``.
    """
    import dataclasses

    from surfid.fit.local import residuals

    inl = np.asarray(fit.inliers, bool)
    order = np.lexsort((point_time[inl], point_run[inl]))
    x, n = points[inl][order], normals[inl][order]
    d, _ = residuals(fit.model, x, n)
    model_n = fit.model.normal_at(x)
    dn = n - model_n
    fr = np.asarray(fit.frame)
    taus = [autocorrelation_time(d), autocorrelation_time(dn @ fr[:3, 0]),
            autocorrelation_time(dn @ fr[:3, 1])]
    tau = float(max(taus))
    cov = np.asarray(fit.covariance) * tau
    stderr = {k: float(v) * math.sqrt(tau) for k, v in dict(fit.stderr).items()}
    return dataclasses.replace(fit, covariance=cov, stderr=stderr), tau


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


BIAS_MARGIN = 0.3
"""Time [s] around each preliminary contact excluded from the free-air samples
of the bias-drift estimate (approach and release)."""


def _free_air(robot, log: ProbeLog, cutoff: float, seg_params) -> np.ndarray:
    """Free-air samples: valid and at least :data:`BIAS_MARGIN` from any contact.

    Contacts come from the hysteresis on the filtered, gravity-compensated
    force before any bias correction (the sensor was zeroed at the reset pose,
    so the remaining offset is small compared with the contact threshold).
    This matters for logs that are mostly in contact, where the median of the
    whole log would be the contact force, not the offset.
    """
    from surfid.contact import hysteresis
    from surfid.filtering import lowpass_wrench
    from surfid.wrench import compensate_gravity

    valid = np.asarray(log.valid, bool)
    comp = compensate_gravity(robot, np.where(valid[:, None], log.q, 0.0), log.wrench)
    comp[~valid] = np.nan
    f = -lowpass_wrench(log.t, comp, cutoff=cutoff, valid=valid)[:, 2]
    state = hysteresis(np.where(valid, f, np.nan), seg_params.enter_force,
                       seg_params.exit_force, ok=valid)
    t = log.t
    near = np.zeros(log.n, bool)
    idx = np.flatnonzero(state)
    if idx.size:
        # dilate the contact samples by BIAS_MARGIN in time
        starts = np.searchsorted(t, t[idx] - BIAS_MARGIN, "left")
        stops = np.searchsorted(t, t[idx] + BIAS_MARGIN, "right")
        mark = np.zeros(log.n + 1, int)
        np.add.at(mark, starts, 1)
        np.add.at(mark, stops, -1)
        near = np.cumsum(mark)[:-1] > 0
    return valid & ~near & ~_still_touching(robot, log, state, f)


BIAS_CLEARANCE = 1.0e-3
"""Height [m] the unloaded tip ball must clear, along the outward normal, the
surface it last touched (or touches next) for a sample to count as free air."""

BIAS_LATERAL = 0.1
"""Distance [m] across the normal within which that clearance test applies."""


def _still_touching(robot, log: ProbeLog, state: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Samples off contact at which the pen may still rest on the surface.

    A pause between contacts is free air only if the tool was lifted by more
    than the spring compression: at a contact's first or last sample ``j``
    the touching ball centre is the unloaded one ``U_j`` raised by the
    compression ``c_j`` along the outward normal ``n_j`` (the tool axis), so
    a sample ``k`` nearby (within :data:`BIAS_LATERAL` across ``n_j``) whose
    unloaded ball centre ``U_k`` has ``(U_k - U_j) . n_j < c_j +``
    :data:`BIAS_CLEARANCE` may still touch (below the exit force). Its
    "free-air" median would be the light contact force, not the sensor
    offset: raster lifts shorter than the compression (10 mm at 4 N, which is
    11.4 mm) do that, and such a stretch read as free air biased the offset
    by the contact force.

    Parameters
    ----------
    state : ndarray of bool, shape (n,)
        Preliminary contacts (hysteresis).
    force : ndarray, shape (n,)
        Filtered normal force [N] (for the compression at the edges).
    """
    from surfid.contact import contact_geometry

    n = log.n
    out = np.zeros(n, bool)
    on = np.asarray(state, bool)
    valid = np.asarray(log.valid, bool)
    prev = np.concatenate([[False], on[:-1]])
    nxt = np.concatenate([on[1:], [False]])
    edges = np.flatnonzero(on & (~prev | ~nxt))  # first and last samples of contacts
    off = np.flatnonzero(~on & valid)
    if edges.size == 0 or off.size == 0:
        return out
    q = np.where(valid[:, None], log.q, 0.0)
    geo = contact_geometry(robot, log.t, q, np.zeros((n, 6)), estimator="tool",
                           compensate_spring=False)
    unloaded, normal = geo.centers_base, geo.normals_tool
    comp = np.nan_to_num(np.maximum(force[edges], 0.0)) / robot.tool.spring_constant
    pos = np.searchsorted(edges, off)
    for side in (pos - 1, pos):  # the contact edge before and after each sample
        ok = (side >= 0) & (side < edges.size)
        j, k = side[ok], off[ok]
        e = edges[j]
        d = unloaded[k] - unloaded[e]
        height = np.einsum("ij,ij->i", d, normal[e])
        lateral = np.linalg.norm(d - height[:, None] * normal[e], axis=1)
        touch = (height < comp[j] + BIAS_CLEARANCE) & (lateral < BIAS_LATERAL)
        out[k[touch]] = True
    return out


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


def _prepare_outdir(outdir: Path, overwrite: bool) -> None:
    if outdir.exists() and not outdir.is_dir():
        raise PipelineError(f"{outdir}: exists and is not a folder")
    if outdir.is_dir() and any(outdir.iterdir()) and not overwrite:
        raise PipelineError(f"{outdir}: exists and is not empty (use --overwrite to replace it)")
    parent = outdir.parent if str(outdir.parent) else Path(".")
    if not parent.exists():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise PipelineError(f"{parent}: cannot create the folder: {err.strerror}") from err


def _make_tmpdir(parent: Path, name: str) -> Path:
    """A new hidden folder beside the output (created with the usual umask)."""
    import secrets

    for _ in range(100):
        tmp = parent / f".{name}.tmp-{secrets.token_hex(4)}"
        try:
            os.mkdir(tmp)
            return tmp
        except FileExistsError:
            continue
        except OSError as err:
            raise PipelineError(f"{parent}: cannot create a temporary folder: {err.strerror}") from err
    raise PipelineError(f"{parent}: cannot create a temporary folder")


def _move_into_place(tmp: Path, outdir: Path) -> None:
    """Replace ``outdir`` by ``tmp`` (both in the same parent folder)."""
    trash = None
    if outdir.exists():
        trash = Path(tempfile.mkdtemp(prefix=f".{outdir.name}.old-", dir=outdir.parent))
        os.rename(outdir, trash / outdir.name)
    try:
        os.rename(tmp, outdir)
    except OSError:
        if trash is not None:
            os.rename(trash / outdir.name, outdir)
        raise
    if trash is not None:
        shutil.rmtree(trash, ignore_errors=True)


def identify(
    input_path: str | os.PathLike[str],
    *,
    robot,
    kinds: Sequence[str] = KINDS,
    nominal: str | os.PathLike[str] | None = None,
    seed: int = 0,
    progress: Progress | None = None,
    format: str | None = None,  # noqa: A002 - mirrors --format
    options: FitOptions | None = None,
    _collector: _Collector | None = None,
) -> FitReport:
    """Steps 1–6 of :func:`run_fit` without writing anything.

    Parameters are those of :func:`run_fit`. The returned report has no
    ``outputs`` and its ``outdir`` is None; ``report["warnings"]`` holds
    every note gathered.
    """
    from surfid import __version__
    from surfid.report.schema import SCHEMA_VERSION, json_safe, surface_entry

    opts = options or FitOptions()
    input_path = Path(input_path)
    col = _Collector() if _collector is None else _collector
    started = time.perf_counter()

    def step(name: str) -> None:
        if progress is not None:
            progress(name, STEPS.index(name), len(STEPS))

    nominals = None
    if nominal is not None:
        from surfid.workcell import load_nominal

        nominals = load_nominal(nominal, robot=robot)

    step("read")
    t0 = time.perf_counter()
    logs, fmt = _read(input_path, robot, format, col)
    col.timing["read"] = time.perf_counter() - t0
    data, contact, wrench = analyse_logs(logs, robot, kinds=kinds, seed=seed, options=opts,
                                         progress=progress, collector=col)

    # surfaces, nominal comparison
    from surfid.workcell import compare_to_nominal, match_nominal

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
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "input": {
            "path": str(input_path),
            "sha256": _sha256(input_path),
            "format": fmt,
            "size_bytes": input_path.stat().st_size if input_path.is_file() else 0,
            "source": first.source,
            "source_sha256": first.source_sha256,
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
    report["timing_s"] = {k: round(v, 4) for k, v in col.timing.items()}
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
    format: str | None = None,  # noqa: A002 - mirrors --format
    overwrite: bool = False,
    options: FitOptions | None = None,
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
    from surfid.report.schema import json_safe

    opts = options or FitOptions()
    outdir = Path(outdir)
    input_path = Path(input_path)
    started = time.perf_counter()
    _prepare_outdir(outdir, overwrite)
    col = _Collector()
    result = identify(input_path, robot=robot, kinds=kinds, nominal=nominal, seed=seed,
                      progress=progress, format=format, options=opts, _collector=col)
    report = dict(result.report)
    data = result.data
    if progress is not None:
        progress("outputs", STEPS.index("outputs"), len(STEPS))
    parent = outdir.parent if str(outdir.parent) else Path(".")
    tmp = _make_tmpdir(parent, outdir.name)
    try:
        files = _write_outputs(tmp, report, data, opts, col, robot, input_path)
        report["warnings"] = col.notes
        report["outputs"] = sorted(p.name for p in files) + ["report.json"]
        col.timing["total"] = time.perf_counter() - started
        report["timing_s"] = {k: round(v, 4) for k, v in col.timing.items()}
        report = json_safe(report)
        import json

        (tmp / "report.json").write_text(json.dumps(report, indent=2, ensure_ascii=False) + "\n",
                                         encoding="utf-8")
        _move_into_place(tmp, outdir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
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
        from surfid.workcell import (
            cell_toml,
            frames_from_report,
            rapid_module,
            ros2_static_yaml,
        )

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
