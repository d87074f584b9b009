"""Stages 3-4, contact: segmentation, contact geometry and the contact points.

The library work is :func:`surfid.contact.segment_contacts`,
:func:`surfid.contact.contact_geometry` (on the run's poses and filtered
wrench, computed once by the wrench stage) and
:class:`surfid.contact.points.ContactPoints`; this module adds the notes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from surfid.contact import SegmentParams, contact_geometry, segment_contacts
from surfid.contact.points import ContactPoints, RunContact
from surfid.errors import FitError
from surfid.io.records import ProbeLog
from surfid.pipeline.notes import Collector
from surfid.robot.poses import RunPoses
from surfid.wrench.offset_error import offset_factors
from surfid.wrench.record import RunWrench

__all__ = ["BIAS_EXTRAPOLATION_WARN", "check_points", "contact_stage", "thin_points"]

BIAS_EXTRAPOLATION_WARN = 5.0
"""Contact time [s] before the first or after the last free-air bias knot above
which the report warns that the bias is extrapolated."""


def contact_stage(i: int, log: ProbeLog, poses: RunPoses, wrench: RunWrench, robot, *,
                  params: SegmentParams, estimator: str, remove_friction: bool,
                  run: int | None, col: Collector) -> RunContact:
    """The contacts of run ``i``: segmentation, geometry and weighted points."""
    valid = np.asarray(log.valid, bool)
    with col.timed("segment"):
        seg = segment_contacts(log.t, wrench.filtered, valid=valid,
                               enter_force=params.enter_force, exit_force=params.exit_force)
    _segment_notes(i, seg, run, col)
    if wrench.bias is not None and seg.segments:
        _check_bias_extrapolation(robot, wrench.bias, seg, col, run)
    with col.timed("geometry"):
        geo = contact_geometry(robot, log.t, np.where(valid[:, None], log.q, np.nan),
                               wrench.filtered, mask=seg.used, estimator=estimator,
                               remove_friction=remove_friction, poses=poses)
    keep = geo.weights > 0
    with col.timed("offset"):  # the sensor offset's error model at the points
        terms = offset_factors(log, wrench.offset_entry, log.t[keep], run=i)
    points = ContactPoints.from_geometry(geo, log.t, i, poses.rotations[keep], terms)
    return RunContact(run=i, segmentation=seg, geometry=geo, points=points)


def _segment_notes(i: int, seg, run: int | None, col: Collector) -> None:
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


def _check_bias_extrapolation(robot, bias, seg, col: Collector, run) -> None:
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


def check_points(logs: Sequence[ProbeLog], contacts: Sequence[RunContact],
                 points: ContactPoints, params: SegmentParams) -> None:
    """Raise FitError when there is nothing to fit (no valid sample, no contact)."""
    n_samples = int(sum(log.n for log in logs))
    n_valid = int(sum(np.count_nonzero(log.valid) for log in logs))
    if points.n == 0 and n_valid == 0:
        raise FitError(
            f"no valid sample among {n_samples} samples (each is flagged invalid: "
            "NaN/Inf, beyond the sensor range or far outside the joint limits; see "
            "surfid info): nothing to fit")
    if points.n == 0:
        fmax = max((float(np.nanmax(c.segmentation.normal_force)) for c in contacts
                    if np.any(np.isfinite(c.segmentation.normal_force))), default=math.nan)
        raise FitError(
            f"no contact found in {n_samples} samples (largest filtered normal force "
            f"{fmax:.2f} N; contact starts at {params.enter_force:g} N): nothing to fit")


def thin_points(points: ContactPoints, max_points: int, col: Collector) -> ContactPoints:
    """At most ``max_points`` points for the fitter, taken evenly (with a note)."""
    thinned, idx = points.thin(max_points)
    if idx.size < points.n:
        col.add("info", "fit", f"{points.n} contact points thinned evenly to "
                f"{idx.size} for the fit (max_points)", count=points.n - idx.size)
    return thinned


def disagreement_note(disagreement: dict | None, col: Collector) -> None:
    """Warn when the tool-axis and force normals disagree for many points."""
    if disagreement and disagreement["p95"] > math.radians(20.0):
        col.add("warning", "geometry", "the tool-axis and force-direction normals disagree by "
                f"more than {math.degrees(disagreement['p95']):.1f}° for 5 % of the points "
                "(friction, cable drag, edges or a compensation error)")
