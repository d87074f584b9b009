"""Batch summaries: ``summary.parquet``, ``summary.csv`` and ``index.html``.

One row per identified surface per session (parameters, standard errors,
RMS, inliers, warnings count), taken from the sessions' ``report.json``; the
index links every session report and failure log and shows the drift of the
cell over time (plane tilt per session, :func:`overview_png`). Everything is
deterministic and written atomically.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from surfid import __version__
from surfid.batch.files import atomic_write_bytes

if TYPE_CHECKING:
    from surfid.batch.engine import SessionResult
    from surfid.batch.pipeline_file import Pipeline

MANIFEST = "manifest.json"


SUMMARY_LEADING = (
    "session",
    "input",
    "format",
    "started",
    "time_source",
    "status",
    "surface",
    "kind",
    "n_inliers",
    "rms_m",
    "warnings",
)
SUMMARY_SKIP = ("extent", "frame", "local", "residuals", "nominal")
"""Nested parts of a report's surface entries left out of the summary table."""


def _flatten(prefix: str, value: Any, row: dict[str, Any]) -> None:
    if isinstance(value, bool):
        row[prefix] = value
    elif isinstance(value, int | float):
        row[prefix] = float(value) if isinstance(value, float) else value
    elif isinstance(value, str):
        row[prefix] = value
    elif isinstance(value, list | tuple) and all(
        isinstance(x, int | float) or x is None for x in value
    ):
        names = "xyz" if len(value) == 3 else [str(i) for i in range(len(value))]
        for n, x in zip(names, value, strict=False):
            row[f"{prefix}_{n}"] = math.nan if x is None else float(x)
    elif isinstance(value, dict):
        for k in sorted(value):
            _flatten(f"{prefix}_{k}", value[k], row)
    elif value is None:
        row[prefix] = math.nan


def summary_rows(results: Sequence[SessionResult]) -> list[dict[str, Any]]:
    """One row per identified surface per successful session.

    ``status`` is the session's :attr:`~surfid.batch.session.SessionResult.outcome`:
    ``ok``, ``no surface`` (the fit ran and identified none; its diagnostic report
    is in the session folder) or ``no fit`` (a pipeline without a fit step). A
    session without any surface gets one row with ``surface`` -1 and an empty
    ``kind``.
    """
    rows = []
    for r in sorted(results, key=lambda r: r.session_id):
        if r.status == "failed" or r.manifest is None:
            continue
        inp = r.manifest["input"]
        report = r.report or {}
        base = {
            "session": r.session_id,
            "input": r.key,
            "format": inp.get("format", ""),
            "started": inp.get("started", ""),
            "time_source": inp.get("time_source", ""),
            "status": r.outcome,
            "warnings": len(report.get("warnings") or ()),
        }
        surfaces = report.get("surfaces") or []
        if not surfaces:
            rows.append({**base, "surface": -1, "kind": ""})
        for i, s in enumerate(surfaces):
            row = {**base, "surface": i, "kind": s.get("kind", "")}
            for k in sorted(s):
                v = s[k]
                if k == "kind" or k in SUMMARY_SKIP:
                    continue
                if k == "stderr" and isinstance(v, dict):
                    for name in sorted(v):
                        _flatten(f"stderr_{name}", v[name], row)
                elif isinstance(v, list) and all(isinstance(x, str) for x in v):
                    row[k] = ";".join(v)
                elif not isinstance(v, dict):
                    _flatten(k, v, row)
            rows.append(row)
    return rows


def summary_frame(results: Sequence[SessionResult]):
    """The summary as a :class:`pandas.DataFrame`.

    Columns: :data:`SUMMARY_LEADING`, then the parameters and uncertainties in
    name order.
    """
    import pandas as pd

    rows = summary_rows(results)
    cols = list(SUMMARY_LEADING)
    extra = sorted({k for row in rows for k in row} - set(cols))
    df = pd.DataFrame(rows, columns=cols + extra)
    for c in ("session", "input", "format", "started", "time_source", "status", "kind"):
        df[c] = df[c].astype("string")
    for c in ("surface", "warnings"):
        df[c] = df[c].astype("int64")
    if "n_inliers" in df:
        df["n_inliers"] = df["n_inliers"].astype("Int64")
    return df


def write_summary(
    out: Path,
    pipe: Pipeline,
    results: Sequence[SessionResult],
    notes: Sequence[str] = (),
) -> None:
    """``summary.parquet``, ``summary.csv`` and ``index.html``, each atomically.

    ``notes`` (what the discovery skipped) are listed in ``index.html``.
    """
    df = summary_frame(results)
    if pipe.output.summary_parquet:
        buf = io.BytesIO()
        df.to_parquet(buf, index=False, engine="pyarrow")
        atomic_write_bytes(out / "summary.parquet", buf.getvalue())
    if pipe.output.summary_csv:
        text = df.to_csv(index=False, lineterminator="\n")
        atomic_write_bytes(out / "summary.csv", text.encode("utf-8"))
    if pipe.output.index_html:
        html = render_index(pipe, results, df, notes)
        atomic_write_bytes(out / "index.html", html.encode("utf-8"))


def _parse_time(text: str) -> datetime | None:
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except (TypeError, ValueError):
        return None
    return t if t.tzinfo is None else t.astimezone(UTC).replace(tzinfo=None)


def overview_png(df) -> bytes | None:
    """PNG of the drift of the cell: plane tilt [deg] per session over time.

    Tilt is the angle between a plane's normal and the base z axis. Without
    planes, the RMS residual [mm] of every surface is shown instead. Drawn
    with matplotlib's Agg canvas (no pyplot state); None without any surface.
    """
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = df[df["kind"] != ""]
    if rows.empty:
        return None
    times = [_parse_time(t) for t in rows["started"].astype(str)]
    # over time when the sessions have distinct start times, else in session order
    use_time = all(t is not None for t in times) and len(set(times)) > 1
    x = times if use_time else list(range(len(rows)))
    planes = rows["kind"] == "plane"
    fig = Figure(figsize=(8.0, 3.2), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if planes.any() and "normal_z" in rows:
        nz = np.abs(rows["normal_z"].to_numpy(dtype=float))
        y = np.degrees(np.arccos(np.clip(nz, 0.0, 1.0)))
        sel = planes.to_numpy()
        ax.plot([xi for xi, s in zip(x, sel, strict=True) if s], y[sel], "o-", ms=4)
        ax.set_ylabel("plane tilt from base z [deg]")
        ax.set_title("Identified plane tilt per session")
    elif "rms_m" in rows:
        for kind in sorted(set(rows["kind"].astype(str))):
            sel = (rows["kind"] == kind).to_numpy()
            y = rows["rms_m"].to_numpy(dtype=float)[sel] * 1e3
            ax.plot(
                [xi for xi, s in zip(x, sel, strict=True) if s],
                y,
                "o",
                ms=4,
                label=kind,
            )
        ax.legend(loc="best")
        ax.set_ylabel("RMS residual [mm]")
        ax.set_title("Fit residual per session")
    else:
        return None
    ax.set_xlabel(
        "session start (log header or file time)"
        if use_time
        else "session (in id order)"
    )
    ax.grid(True, alpha=0.3)
    if use_time:
        fig.autofmt_xdate()
    else:
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Software": None})
    return buf.getvalue()


def _esc(x: Any) -> str:
    import html

    return html.escape("" if x is None else str(x), quote=True)


def _fmt_mm(x: Any) -> str:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return ""
    return "" if math.isnan(v) else f"{v * 1e3:.3f}"


def render_index(
    pipe: Pipeline, results: Sequence[SessionResult], df, notes: Sequence[str] = ()
) -> str:
    """``index.html``: counts, the overview plot, a table linking every session.

    Sessions without a surface are marked "no surface"; the files the
    discovery skipped (``notes``) are listed at the end.

    Self-contained (the plot is an embedded PNG) and deterministic: the same
    results give the same bytes.
    """
    import base64

    ok = [r for r in results if r.status != "failed"]
    failed = [r for r in results if r.status == "failed"]
    no_surface = sum(r.outcome == "no surface" for r in ok)
    png = overview_png(df)
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>surfid batch: {_esc(pipe.name)}</title>",
        "<style>body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}"
        "th{background:#eee}.failed{color:#a00}</style></head><body>",
        f"<h1>surfid batch: {_esc(pipe.name)}</h1>",
        f"<p>{_esc(pipe.description)}</p>" if pipe.description else "",
        f"<p>Pipeline <code>{_esc(Path(pipe.path).name)}</code> "
        f"(steps: {_esc(', '.join(pipe.steps))}; hash {pipe.sha256[:12]}), "
        f"surfid {_esc(__version__)}. {len(results)} sessions: {len(ok)} processed "
        f"({no_surface} with no surface identified), "
        f'<span class="failed">{len(failed)} failed</span>. '
        'Tables: <a href="summary.csv">summary.csv</a>, '
        '<a href="summary.parquet">summary.parquet</a>, '
        '<a href="failures.csv">failures.csv</a>.</p>',
    ]
    if png is not None:
        data = base64.b64encode(png).decode("ascii")
        parts.append(
            f'<p><img alt="overview plot" src="data:image/png;base64,{data}"></p>'
        )
    parts.append(
        "<h2>Sessions</h2><table><tr><th>session</th><th>input</th>"
        "<th>started</th><th>surfaces</th><th>RMS [mm]</th>"
        "<th>warnings</th></tr>"
    )
    by_session: dict[str, list[dict[str, Any]]] = {}
    for row in df.to_dict("records"):
        by_session.setdefault(str(row["session"]), []).append(row)
    for r in ok:
        outputs = (r.manifest or {}).get("outputs", {})
        page = "report.html" if "report.html" in outputs else MANIFEST
        rows = by_session.get(r.session_id, [])
        kinds = ", ".join(str(x["kind"]) for x in rows if x["kind"]) or (
            "no surface" if r.outcome == "no surface" else "none"
        )
        rms = ", ".join(_fmt_mm(x.get("rms_m")) for x in rows if x["kind"])
        started = (r.manifest or {}).get("input", {}).get("started", "")
        warn = rows[0]["warnings"] if rows else 0
        parts.append(
            f'<tr><td><a href="sessions/{_esc(r.session_id)}/{page}">'
            f"{_esc(r.session_id)}</a></td><td>{_esc(r.key)}</td><td>{_esc(started)}</td>"
            f"<td>{_esc(kinds)}</td><td>{_esc(rms)}</td><td>{warn}</td></tr>"
        )
    parts.append("</table>")
    if failed:
        parts.append(
            '<h2 class="failed">Failures</h2><table><tr><th>input</th>'
            "<th>error</th><th>log</th></tr>"
        )
        for r in failed:
            parts.append(
                f"<tr><td>{_esc(r.key)}</td><td>{_esc(r.error)}</td>"
                f'<td><a href="logs/{_esc(r.session_id)}.log">log</a></td></tr>'
            )
        parts.append("</table>")
    if notes:
        parts.append("<h2>Skipped</h2><ul>")
        parts.extend(f"<li>{_esc(n)}</li>" for n in notes)
        parts.append("</ul>")
    parts.append("</body></html>\n")
    return "\n".join(p for p in parts if p)
