"""Assembly of ``report.json``: the report's sections from the stage records.

The pipeline hands over its records (:class:`surfid.wrench.record.RunWrench`,
:class:`surfid.contact.points.RunContact`, :class:`surfid.contact.points.ContactPoints`,
the fitted surfaces) and this module builds the arrays behind the report
(:class:`surfid.report.FitData`) and every section of it: ``input``,
``robot``, ``payload``, ``wrench``, ``contact``, ``surfaces`` and
``nominal``. Nothing is computed here that a stage computed already. See
``docs/report.md``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from surfid.contact.points import ContactPoints, RunContact
from surfid.errors import PipelineError
from surfid.io.records import ProbeLog
from surfid.report import FitData
from surfid.wrench.record import RunWrench

__all__ = [
    "NORMAL_ESTIMATORS",
    "contact_section",
    "created_utc",
    "fit_data",
    "input_section",
    "payload_section",
    "report_dict",
    "robot_section",
    "source_date_epoch",
    "surfaces_section",
    "timings",
    "wrench_section",
]

NORMAL_ESTIMATORS = {
    "auto": "per sample: friction-corrected force direction where it is "
            "trustworthy, tool axis elsewhere",
    "tool": "tool axis -z_S",
    "force": "friction-corrected contact-force direction",
}
"""The report's description of each normal estimator."""

Note = tuple[str, str, str]
"""A note for the report's warnings: ``(kind, step, message)``."""


def fit_data(logs: Sequence[ProbeLog], wrenches: Sequence[RunWrench],
             contacts: Sequence[RunContact], points: ContactPoints, *, fits: Sequence[Any],
             inflation: Sequence[float], thresholds: Mapping[str, Any], robot) -> FitData:
    """The arrays behind the report, from the processed runs (parallel sequences)
    and the contact points given to the fit."""
    segments = tuple((float(s.t_start), float(s.t_stop), c.run)
                     for c in contacts for s in c.segmentation.segments)
    return FitData(
        t=np.concatenate([log.t for log in logs]),
        run=np.concatenate([np.full(log.n, c.run) for log, c in zip(logs, contacts, strict=True)]),
        q=np.concatenate([np.where(log.valid[:, None], log.q, np.nan) for log in logs]),
        normal_force=np.concatenate([w.normal_force for w in wrenches]),
        raw_normal_force=np.concatenate([-w.compensated[:, 2] for w in wrenches]),
        used=np.concatenate([c.segmentation.used for c in contacts]),
        tcp_base=np.concatenate([c.geometry.centers_base for c in contacts]),
        points_base=points.points, normals_base=points.normals, point_time=points.time,
        point_run=points.run, force_base=points.force, weights=points.weights,
        fits=tuple(fits), stderr_inflation=tuple(inflation), segments=segments,
        thresholds=dict(thresholds), robot=robot,
    )


def normals_disagreement(contacts: Sequence[RunContact]) -> dict[str, float] | None:
    """Angle [rad] between the tool-axis and force normals over the weighted
    samples: median, 95th percentile, maximum and weighted mean (None if none)."""
    angles, w = [], []
    for c in contacts:
        geo = c.geometry
        ok = (geo.weights > 0) & np.isfinite(geo.angle)
        angles.append(geo.angle[ok])
        w.append(geo.weights[ok])
    ang = np.concatenate(angles) if angles else np.zeros(0)
    if not ang.size:
        return None
    return {"median": float(np.median(ang)), "p95": float(np.percentile(ang, 95)),
            "max": float(ang.max()),
            "mean_weighted": float(np.average(ang, weights=np.concatenate(w)))}


def contact_section(logs: Sequence[ProbeLog], contacts: Sequence[RunContact], *,
                    n_points: int, n_unassigned: int, thresholds: Mapping[str, Any],
                    estimator: str, n_used: int) -> dict[str, Any]:
    """The report's ``contact`` section."""
    segs = [(c.run, s) for c in contacts for s in c.segmentation.segments]
    per_run = [{"run": c.run, **c.geometry.to_dict()} for c in contacts]
    return {
        "segments": [[float(s.t_start), float(s.t_stop)] for _, s in segs],
        "segment_runs": [r for r, _ in segs],
        "n_samples": int(sum(log.n for log in logs)),
        "n_in_contact": int(sum(np.count_nonzero(c.segmentation.in_contact) for c in contacts)),
        "n_used": int(n_used),
        "n_points": int(n_points),
        "n_points_unassigned": int(n_unassigned),
        "thresholds": dict(thresholds),
        "segment_details": [{"run": r, **s.to_dict()} for r, s in segs],
        "normals": {
            "estimator": estimator,
            "description": NORMAL_ESTIMATORS.get(estimator, ""),
            "fraction_force": [g.get("fraction_force") for g in per_run],
            "disagreement_rad": normals_disagreement(contacts),
            "per_run": per_run,
        },
    }


def wrench_section(wrenches: Sequence[tuple[int, RunWrench]], cutoff: float) -> dict[str, Any]:
    """The report's ``wrench`` section from ``(run index, RunWrench)`` of the
    runs whose bias removal was asked."""
    bias = []
    for i, w in wrenches:
        if w.bias is not None:
            bias.append({"run": i, **w.bias.to_dict()})
        elif w.bias_error is not None:
            bias.append({"run": i, "method": None, "error": w.bias_error})
    return {"cutoff_hz": cutoff, "bias": bias, "payload_model": "robot description"}


def surfaces_section(data: FitData, nominals, *, source: str
                     ) -> tuple[list[dict[str, Any]], list[Any], dict[str, Any] | None, list[Note]]:
    """The report's ``surfaces``, their object frames, the ``nominal`` section
    and the notes of the nominal comparison (in order).

    The object frames are built once (:func:`surfid.report.schema.surface_record`)
    and carry what ``cell.toml`` writes (the report's surface parameters and
    nominal deviation), as :func:`surfid.cell.frames.frames_from_report` would
    read them back.
    """
    from surfid.cell.frames import _surface_params, compare_to_nominal, match_nominal
    from surfid.report.schema import surface_record

    surfaces, frames, notes = [], [], []
    used: set[str] = set()
    for k, fit in enumerate(data.fits):
        pts = data.inlier_points(k)
        nom_entry = None
        name = f"{fit.kind}_{k}"
        if nominals is not None:
            match = match_nominal(fit.model, pts.mean(axis=0), nominals)
            if match is None:
                notes.append(("warning", "nominal",
                              f"surface {k} ({fit.kind}): no nominal {fit.kind} to compare with"))
            else:
                nom_entry = compare_to_nominal(fit.model, pts, match)
                if match.name in used:
                    notes.append(("warning", "nominal", f"surface {k} ({fit.kind}) matches "
                                  f"nominal {match.name!r}, already matched by another surface"))
                else:
                    name = match.name
                used.add(match.name)
                if nom_entry.get("normal_flipped"):
                    notes.append(("warning", "nominal", f"nominal {match.name!r}: its normal "
                                  "points into the material; compared with the flipped normal"))
        entry, frame = surface_record(fit, data.points_base, data.normals_base, index=k,
                                      name=name, nominal=nom_entry, source=source)
        entry["stderr_inflation"] = float(data.stderr_inflation[k])
        surfaces.append(entry)
        frames.append(dataclasses.replace(frame, surface=_surface_params(entry),
                                          nominal=entry.get("nominal")))
    section = None
    if nominals is not None:
        missing = [n.name for n in nominals if n.name not in used]
        for m in missing:
            notes.append(("warning", "nominal",
                          f"nominal surface {m!r} was not identified in the data"))
        section = {"surfaces": [n.name for n in nominals], "unmatched": missing}
    return surfaces, frames, section, notes


def report_dict(*, input: dict[str, Any], robot, settings: dict[str, Any],
                wrench: dict[str, Any], contact: dict[str, Any], surfaces: list[dict[str, Any]],
                nominal: dict[str, Any] | None) -> dict[str, Any]:
    """The ``report.json`` dict, its ``warnings``, ``outputs`` and ``timing_s`` still empty."""
    from surfid import __version__
    from surfid.report.schema import SCHEMA_VERSION

    return {
        "schema_version": SCHEMA_VERSION,
        "surfid_version": __version__,
        "created_utc": created_utc(),
        "input": input,
        "robot": robot_section(robot),
        "payload": payload_section(robot),
        "settings": settings,
        "wrench": wrench,
        "contact": contact,
        "surfaces": surfaces,
        "nominal": nominal,
        "warnings": [],
        "outputs": [],
        "timing_s": {},
    }


def started(logs: Sequence[ProbeLog]) -> str | None:
    """When the log was recorded, as its header says (``started``, ``start`` or ``date``)."""
    for log in logs:
        for key in ("started", "start", "date"):
            value = log.meta.get(key)
            if value:
                return str(value)
    return None


def input_section(input_path: Path, fmt: str, logs: Sequence[ProbeLog]) -> dict[str, Any]:
    """The report's ``input`` section: the file, its format and its runs."""
    from surfid._files import file_sha256

    first = logs[0]
    return {
        "path": str(input_path),
        "sha256": file_sha256(input_path) if input_path.is_file() else "",
        "format": fmt,
        "size_bytes": input_path.stat().st_size if input_path.is_file() else 0,
        "source": first.source,
        "source_sha256": first.source_sha256,
        "started": started(logs),
        "runs": [{"run": i, "n_samples": log.n, "t_start_s": float(log.t[0]) if log.n else None,
                  "t_end_s": float(log.t[-1]) if log.n else None, "format": log.format,
                  "robot": log.robot} for i, log in enumerate(logs)],
    }


def payload_section(robot) -> dict[str, Any]:
    """The report's ``payload`` section (the robot description's payload, in S)."""
    p = robot.payload
    return {"mass_kg": float(p.mass), "cog_m": [float(x) for x in p.cog],
            "gravity_m_s2": float(p.gravity), "frame": "sensor",
            "source": f"robot description {robot.name} ({robot.source})"}


def robot_section(robot) -> dict[str, Any]:
    """The report's ``robot`` section (the description, and its TOML's hash)."""
    from surfid.robot.describe import robot_to_dict

    d = {"name": robot.name, "source": str(robot.source),
         "placeholders": list(robot.placeholders), "description": robot_to_dict(robot)}
    if robot.toml_text:
        d["toml_sha256"] = hashlib.sha256(robot.toml_text.encode("utf-8")).hexdigest()
    return d


def source_date_epoch() -> int | None:
    """``$SOURCE_DATE_EPOCH`` [s] if set (reproducible outputs), else None."""
    text = os.environ.get("SOURCE_DATE_EPOCH")
    if text is None or text == "":
        return None
    try:
        return int(text)
    except ValueError:
        raise PipelineError(f"SOURCE_DATE_EPOCH: expected whole seconds since 1970-01-01 UTC, "
                            f"got {text!r}") from None


def created_utc() -> str:
    """The report's creation time: now, or ``$SOURCE_DATE_EPOCH`` when set."""
    epoch = source_date_epoch()
    when = datetime.now(UTC) if epoch is None else datetime.fromtimestamp(epoch, UTC)
    return when.isoformat(timespec="seconds")


def timings(timing: Mapping[str, float]) -> dict[str, float]:
    """Step timings [s] for the report; none when ``$SOURCE_DATE_EPOCH`` asks for
    reproducible outputs (they are the only other thing that changes run to run)."""
    if source_date_epoch() is not None:
        return {}
    return {k: round(v, 4) for k, v in timing.items()}

