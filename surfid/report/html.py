"""``report.html``: one self-contained page that opens offline.

Sections: a summary table of the surfaces (values ± standard error in mm and
degrees, deviations from the nominal placement), the contact force against
time with the contact segments shaded and the thresholds drawn, an
interactive 3-D view of the TCP path, the contact points and the fitted
primitives (a small canvas viewer written here in vanilla JavaScript:
orthographic projection, drag to rotate, shift-drag to pan, wheel to zoom,
double-click to reset), residual histograms and normal-deviation plots per
surface, and the provenance with every warning. The plots are inline SVG drawn
here from the same arrays (long time series thinned to what the pixels show,
:func:`envelope`); nothing is loaded from the network and no plotting library
is needed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from surfid.fit.primitives import Cylinder, Plane, Sphere
from surfid.report import FitData
from surfid.report.html_assets import (
    _CSS,
    _JS,
)
from surfid.report.mesh import colour
from surfid.report.plots import (  # noqa: F401 - re-exported
    _e,
    envelope,
    force_plot,
    residual_plots,
)

__all__ = ["MAX_VIEW_POINTS", "render_html", "wireframes", "write_html"]

MAX_VIEW_POINTS = 4000
"""Most contact points (and path vertices) sent to the 3-D viewer."""


# --------------------------------------------------------------------------
# wireframes of the primitives, bounded to the probed extent


def _arc(start: float, width: float, k: int) -> NDArray[np.float64]:
    return start + np.linspace(0.0, width, k)


def _angle_range(angles: NDArray[np.float64]) -> tuple[float, float]:
    a = np.sort(np.mod(angles, 2.0 * np.pi))
    gaps = np.diff(np.concatenate([a, [a[0] + 2.0 * np.pi]]))
    k = int(np.argmax(gaps))
    return float(a[(k + 1) % a.size]), 2.0 * np.pi - float(gaps[k])


def _clip_line(ring: NDArray[np.float64], p0, d) -> tuple[float, float] | None:
    """Parameter range of the line p0 + s d inside the convex polygon ``ring`` (CCW)."""
    lo, hi = -np.inf, np.inf
    m = ring.shape[0]
    for i in range(m):
        a, b = ring[i], ring[(i + 1) % m]
        e = b - a
        nrm = np.array([e[1], -e[0]])  # outward for a CCW ring
        denom = nrm @ d
        num = nrm @ (a - p0)
        if abs(denom) < 1e-15:
            if num < 0.0:
                return None
            continue
        s = num / denom
        if denom > 0.0:
            hi = min(hi, s)
        else:
            lo = max(lo, s)
    return (lo, hi) if hi > lo else None


def wireframes(model, points: NDArray[np.float64], *, k: int = 48) -> list[list[list[float]]]:
    """Polylines [m] outlining ``model`` over the probed ``points``.

    Plane: the convex hull of the projected points and a grid clipped to it;
    cylinder: arcs at both ends and the middle plus generator lines over the
    probed angle; sphere: latitude circles and meridians of the probed cap.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    lines: list[NDArray[np.float64]] = []
    if isinstance(model, Plane):
        from scipy.spatial import ConvexHull, QhullError

        from surfid.cell.frames import frame_axes

        f = frame_axes(model, p)
        uv = (p - f[:3, 3]) @ f[:3, :2]
        try:
            ring = uv[ConvexHull(uv).vertices]
        except (QhullError, ValueError):
            lo, hi = uv.min(axis=0), uv.max(axis=0) + 1e-6
            ring = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        closed = np.vstack([ring, ring[:1]])
        lines.append(closed)
        span = np.ptp(ring, axis=0)
        step = max(float(span.max()) / 8.0, 1e-6)
        for axis in (0, 1):
            d = np.eye(2)[axis]
            other = 1 - axis
            vals = np.arange(ring[:, other].min() + step / 2, ring[:, other].max(), step)
            for v in vals:
                p0 = np.zeros(2)
                p0[other] = v
                r = _clip_line(ring, p0, d)
                if r is not None:
                    lines.append(np.array([p0 + r[0] * d, p0 + r[1] * d]))
        return [(f[:3, 3] + ln @ f[:3, :2].T).tolist() for ln in lines]
    if isinstance(model, Cylinder):
        f = model.frame()
        local = (p - f[:3, 3]) @ f[:3, :3]
        start, width = _angle_range(np.arctan2(local[:, 1], local[:, 0]))
        z0, z1 = float(local[:, 2].min()), float(local[:, 2].max())
        r = model.radius
        ang = _arc(start, width, k)
        for z in (z0, 0.5 * (z0 + z1), z1):
            lines.append(np.stack([r * np.cos(ang), r * np.sin(ang), np.full(k, z)], axis=1))
        for a in _arc(start, width, 9):
            lines.append(np.array([[r * math.cos(a), r * math.sin(a), z0],
                                   [r * math.cos(a), r * math.sin(a), z1]]))
        return [(f[:3, 3] + ln @ f[:3, :3].T).tolist() for ln in lines]
    if isinstance(model, Sphere):
        f = model.frame(p)
        u = (p - model.center) / np.linalg.norm(p - model.center, axis=1, keepdims=True)
        polar = float(np.arccos(np.clip((u @ f[:3, 2]).min(), -1.0, 1.0)))
        polar = max(polar, 1e-3)
        r = model.radius
        phi = np.linspace(0.0, 2.0 * np.pi, k)
        for th in np.linspace(polar / 3.0, polar, 3):
            lines.append(np.stack([r * math.sin(th) * np.cos(phi), r * math.sin(th) * np.sin(phi),
                                   np.full(k, r * math.cos(th))], axis=1))
        th = np.linspace(0.0, polar, k // 2)
        for ph in np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False):
            lines.append(np.stack([r * np.sin(th) * math.cos(ph), r * np.sin(th) * math.sin(ph),
                                   r * np.cos(th)], axis=1))
        return [(model.center + ln @ f[:3, :3].T).tolist() for ln in lines]
    raise TypeError(f"model: expected Plane, Cylinder or Sphere, got {type(model).__name__}")


# --------------------------------------------------------------------------
# plots


def _pm(v: float | None, se: float | None, scale: float, prec: int) -> str:
    if v is None:
        return "–"
    s = f"{v * scale:.{prec}f}"
    if se is None:
        return s + " <span class='undet'>± undetermined</span>"
    return f"{s} ± {se * scale:.{prec}f}"


def _vec_pm(v, se, scale: float, prec: int) -> str:
    se = se if se is not None else [None] * 3
    return "(" + ", ".join(_pm(a, b, scale, prec) for a, b in zip(v, se, strict=True)) + ")"


def _deg(x: float | None) -> float | None:
    return None if x is None else math.degrees(x)


def _surface_rows(s: Mapping[str, Any]) -> list[tuple[str, str]]:
    se = s.get("stderr", {})
    rows = []
    if s["kind"] == "plane":
        rows.append(("normal (unit)", "(" + ", ".join(f"{x:.5f}" for x in s["normal"]) + ")"
                     + f" ± {_fmt_deg(se.get('normal_angle_rad'))}"))
        fr_se = (s.get("frame") or {}).get("position_stderr_m") or [None] * 3
        rows.append(("point [mm]", "(" + ", ".join(f"{x * 1e3:.2f}" for x in s["point_m"]) + ")"
                     + f" ± {_fmt_mm(fr_se[2])} along the normal"))
        rows.append(("offset n·x [mm]", _pm(s["offset_m"], se.get("offset_m"), 1e3, 3)))
        flat = _flatness_text(s.get("flatness"))
        if flat:
            rows.append(("flatness", flat))
    elif s["kind"] == "cylinder":
        rows.append(("axis direction", "(" + ", ".join(f"{x:.5f}" for x in s["axis_direction"])
                     + f") ± {_fmt_deg(se.get('axis_angle_rad'))}"))
        rows.append(("axis point [mm]", _vec_pm(s["axis_point_m"], se.get("axis_point_m"), 1e3, 2)
                     + f"; across the axis ± {_fmt_mm(se.get('axis_position_m'))}"))
        rows.append(("radius [mm]", _pm(s["radius_m"], se.get("radius_m"), 1e3, 3)))
    else:
        rows.append(("centre [mm]", _vec_pm(s["center_m"], se.get("center_m"), 1e3, 3)))
        rows.append(("radius [mm]", _pm(s["radius_m"], se.get("radius_m"), 1e3, 3)))
    ext = s.get("extent", {})
    parts = []
    if "size_x_m" in ext:
        parts.append(f"{ext['size_x_m'] * 1e3:.0f} × {ext['size_y_m'] * 1e3:.0f} mm")
    if "angle_rad" in ext:
        parts.append(f"{math.degrees(ext['angle_rad']):.1f}° over {ext['length_m'] * 1e3:.0f} mm")
    if "half_angle_rad" in ext:
        parts.append(f"cap half-angle {math.degrees(ext['half_angle_rad']):.1f}°")
    rows.append(("probed extent", "; ".join(parts) or "–"))
    fr = s.get("frame", {})
    if fr:
        pos = ", ".join(f"{x * 1e3:.2f}" for x in fr["position_m"])
        q = ", ".join(f"{x:.5f}" for x in fr["quaternion_xyzw"])
        rows.append(("object frame", f"origin ({pos}) mm, quaternion xyzw ({q}); free: "
                     + (", ".join(fr.get("free_axes", [])) or "none")))
    if s.get("poorly_determined"):
        rows.append(("poorly determined", "<span class='warn'>"
                     + _e(", ".join(s["poorly_determined"])) + "</span>"))
    nom = s.get("nominal")
    if nom:
        bits = [f"nominal <b>{_e(nom.get('name', ''))}</b>"]
        if nom.get("tilt_rad") is not None:
            bits.append(f"tilt {math.degrees(nom['tilt_rad']):.3f}°")
        if nom.get("offset_m") is not None:
            bits.append(f"offset {nom['offset_m'] * 1e3:+.2f} mm")
        if nom.get("axis_shift_m") is not None:
            bits.append(f"axis shift {nom['axis_shift_m'] * 1e3:.2f} mm")
        if nom.get("center_shift_m") is not None:
            bits.append(f"centre shift {nom['center_shift_m'] * 1e3:.2f} mm")
        if nom.get("radius_diff_m") is not None:
            bits.append(f"radius {nom['radius_diff_m'] * 1e3:+.2f} mm")
        rows.append(("vs nominal", ", ".join(bits)))
    return rows


def _fmt_deg(x: float | None) -> str:
    return "undetermined" if x is None else f"{math.degrees(x):.4f}°"


def _flatness_text(flat) -> str:
    """'flat to X mm (peak to valley), RMS Y mm; rejected: ...' (HTML-escaped)."""
    if not flat or flat.get("peak_to_valley_m") is None:
        return ""
    text = (f"flat to {flat['peak_to_valley_m'] * 1e3:.2f} mm (peak to valley), RMS "
            f"{flat['rms_m'] * 1e3:.2f} mm")
    if flat.get("rejected_kind") and flat.get("rejected_radius_m") is not None:
        text += (f"; best curved alternative rejected: {flat['rejected_kind']} R "
                 f"{flat['rejected_radius_m']:.2f} m, sagitta "
                 f"{flat['rejected_sagitta_m'] * 1e3:.2f} mm")
        if flat.get("floor_m") is not None:
            text += f" (systematic floor {flat['floor_m'] * 1e3:.2f} mm)"
    return _e(text)


def _fmt_mm(x: float | None) -> str:
    return "undetermined" if x is None else f"{x * 1e3:.3f} mm"


def _summary_table(report: Mapping[str, Any]) -> str:
    surfaces = report.get("surfaces", [])
    if not surfaces:
        return "<p class='warn'>No surface was identified.</p>"
    head = ("<table class='summary'><tr><th></th><th>surface</th><th>kind</th><th>inliers</th>"
            "<th>RMS [mm]</th><th>parameters (base frame; ± 1 standard error)</th></tr>")
    rows = []
    for i, s in enumerate(surfaces):
        r, g, b = (int(255 * c) for c in colour(i))
        detail = "".join(f"<tr><td class='k'>{_e(k)}</td><td>{v}</td></tr>"
                         for k, v in _surface_rows(s))
        rows.append(
            f"<tr><td><span class='sw' style='background:rgb({r},{g},{b})'></span></td>"
            f"<td>{_e(s['name'])}</td><td>{_e(s['kind'])}</td><td>{s['n_inliers']}</td>"
            f"<td>{s['rms_m'] * 1e3:.3f}</td><td><table class='params'>{detail}</table></td></tr>"
        )
    return head + "".join(rows) + "</table>"


def _kv_table(d: Mapping[str, Any]) -> str:
    rows = "".join(f"<tr><td class='k'>{_e(k)}</td><td>{_e(v)}</td></tr>" for k, v in d.items())
    return f"<table class='kv'>{rows}</table>"


def _warnings(report: Mapping[str, Any]) -> str:
    ws = report.get("warnings", [])
    if not ws:
        return "<p>No warnings.</p>"
    items = []
    for w in ws:
        line = f" (line {w['line']})" if w.get("line") else ""
        count = f" ×{w['count']}" if w.get("count", 1) != 1 else ""
        items.append(f"<li><span class='tag {_e(w['kind'])}'>{_e(w['kind'])}</span> "
                     f"<b>{_e(w.get('step', ''))}</b>: {_e(w['message'])}{line}{count}</li>")
    return "<ul class='warnings'>" + "".join(items) + "</ul>"


# --------------------------------------------------------------------------
# viewer data


def _subsample(n: int, k: int) -> NDArray[np.intp]:
    if n <= k:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, k).round().astype(np.intp))


def viewer_data(data: FitData, report: Mapping[str, Any]) -> dict[str, Any]:
    """JSON-ready scene for the 3-D viewer (millimetres, rounded)."""
    lab = data.labels
    idx = _subsample(data.points_base.shape[0], MAX_VIEW_POINTS)
    pts = np.round(data.points_base[idx] * 1e3, 2)
    path_ok = np.all(np.isfinite(data.tcp_base), axis=1)
    path_idx = np.flatnonzero(path_ok)
    path_idx = path_idx[_subsample(path_idx.size, MAX_VIEW_POINTS)]
    # break the path where runs change or samples were dropped
    stride = max(1.0, path_ok.size / MAX_VIEW_POINTS)
    verts = np.round(data.tcp_base[path_idx] * 1e3, 2).tolist()
    gaps = np.zeros(path_idx.size, dtype=bool)
    if path_idx.size > 1:
        gaps[1:] = ((data.run[path_idx[1:]] != data.run[path_idx[:-1]])
                    | (np.diff(path_idx) > 3 * stride + 2))
    path: list[list[float] | None] = []
    for v, gap in zip(verts, gaps.tolist(), strict=True):
        if gap:
            path.append(None)
        path.append(v)
    surfaces = []
    names = [s["name"] for s in report.get("surfaces", [])]
    for i, fit in enumerate(data.fits):
        wires = wireframes(fit.model, data.inlier_points(i))
        surfaces.append({
            "name": names[i] if i < len(names) else f"{fit.model.kind}_{i}",
            "color": [round(c, 3) for c in colour(i)],
            "lines": [np.round(np.asarray(w) * 1e3, 2).tolist() for w in wires],
        })
    colors = [[round(c, 3) for c in colour(i)] for i in range(len(data.fits))]
    return {
        "units": "mm",
        "points": [[*p, int(k)] for p, k in zip(pts.tolist(), lab[idx].tolist(), strict=True)],
        "path": path,
        "surfaces": surfaces,
        "colors": colors,
        "n_points_total": int(data.points_base.shape[0]),
    }


# --------------------------------------------------------------------------
# page

def _script_json(obj: Any) -> str:
    """JSON safe to embed in a <script> element (non-finite numbers as null)."""
    try:
        text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError):  # numpy scalars or NaN: the slow, thorough way
        from surfid.report.schema import json_safe

        text = json.dumps(json_safe(obj), separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def render_html(report: Mapping[str, Any], data: FitData) -> str:
    """The text of ``report.html``.

    Parameters
    ----------
    report : mapping
        ``report.json``.
    data : FitData
        The arrays behind it.

    Returns
    -------
    str
        A complete HTML document with no external references.
    """
    inp = report.get("input", {})
    robot = report.get("robot", {})
    payload = report.get("payload", {})
    contact = report.get("contact", {})
    scene = viewer_data(data, report)
    legend = "".join(
        f"<span><span class='sw' style='background:rgb"
        f"({int(255 * s['color'][0])},{int(255 * s['color'][1])},{int(255 * s['color'][2])})'>"
        f"</span> {_e(s['name'])}</span>" for s in scene["surfaces"])
    res_imgs = "".join(f"<figure>{svg}</figure>" for svg in residual_plots(data, report))
    normals = contact.get("normals", {}) or {}
    dis = normals.get("disagreement_rad") or {}
    dis_text = ", ".join(f"{k} {math.degrees(v):.2f}°" for k, v in dis.items()
                         if isinstance(v, int | float)) or "–"
    provenance = {
        "input": inp.get("path", ""),
        "format": inp.get("format", ""),
        "sha256": inp.get("sha256", ""),
        "robot": f"{robot.get('name', '')} ({robot.get('source', '')})",
        "robot placeholders": ", ".join(robot.get("placeholders", [])) or "none",
        "payload": (f"{payload.get('mass_kg', float('nan')):.3f} kg, COG "
                    + ", ".join(f"{x * 1e3:.1f}" for x in payload.get("cog_m", []))
                    + f" mm in S ({payload.get('source', '')})"),
        "normal estimator": f"{normals.get('estimator', '')}; disagreement {dis_text}",
        "contact": (f"{len(contact.get('segments', []))} segments, "
                    f"{contact.get('n_used', 0)} of {contact.get('n_samples', 0)} samples used"),
        "settings": json.dumps(report.get("settings", {}), sort_keys=True),
        "surfid": f"{report.get('surfid_version', '')} (report schema "
                  f"{report.get('schema_version', '')})",
        "created": report.get("created_utc", ""),
    }
    title = f"surfid report – {Path(str(inp.get('path', ''))).name}"
    n_warn = len(report.get("warnings", []))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<title>{_e(title)}</title>
<style>{_CSS}</style></head>
<body>
<header><h1>{_e(title)}</h1>
<p>{len(report.get('surfaces', []))} surface(s) identified; {n_warn} warning(s).
Human-readable values in mm and degrees; report.json holds SI values.</p></header>
<main>
<h2>Surfaces</h2>
{_summary_table(report)}
<h2>Contact force</h2>
<figure>{force_plot(data)}</figure>
<h2>3-D view</h2>
<div id="viewer-ui">
<label><input type="checkbox" id="show-points" checked> contact points
({scene['n_points_total']}, {len(scene['points'])} shown)</label>
<label><input type="checkbox" id="show-path" checked> TCP path</label>
<label><input type="checkbox" id="show-surfaces" checked> fitted surfaces</label>
<span class="legend">{legend}</span>
<br>Drag to rotate, shift-drag (or right-drag) to pan, wheel to zoom, double-click to reset.
Coordinates in mm, robot base frame (z up).</div>
<div id="viewer-wrap"><canvas id="viewer" width="1100" height="560"></canvas></div>
<h2>Residuals</h2>
{res_imgs or "<p>No surface.</p>"}
<h2>Warnings</h2>
{_warnings(report)}
<h2>Provenance</h2>
{_kv_table(provenance)}
</main>
<script type="application/json" id="surfid-scene">{_script_json(scene)}</script>
<script>{_JS}</script>
</body></html>
"""


def write_html(path: str | Path, report: Mapping[str, Any], data: FitData) -> Path:
    """Write :func:`render_html` to ``path`` (UTF-8, atomically) and return the path."""
    from surfid._files import atomic_write_text

    p = Path(path)
    atomic_write_text(p, render_html(report, data))
    return p
