"""``report.html``: one self-contained page that opens offline.

Sections: a summary table of the surfaces (values ± standard error in mm and
degrees, deviations from the nominal placement), the contact force against
time with the contact segments shaded and the thresholds drawn, an
interactive 3-D view of the TCP path, the contact points and the fitted
primitives (a small canvas viewer written here in vanilla JavaScript:
orthographic projection, drag to rotate, shift-drag to pan, wheel to zoom,
double-click to reset), residual histograms and normal-deviation plots per
surface, and the provenance with every warning. Plots are matplotlib (Agg)
PNGs embedded as base64; nothing is loaded from the network.
"""

from __future__ import annotations

import base64
import html
import io
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from surfid.fit.primitives import Cylinder, Plane, Sphere
from surfid.report import FitData
from surfid.report.mesh import colour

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


def _png(fig) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=96)
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def force_plot(data: FitData) -> str:
    """PNG data URL: normal force against time per run, contacts shaded, thresholds."""
    runs = sorted(set(int(r) for r in np.unique(data.run))) or [0]
    shown = runs[:6]
    fig = _figure(9.0, 2.6 * len(shown))
    axes = fig.subplots(len(shown), 1, squeeze=False)[:, 0]
    enter = data.thresholds.get("enter_force_N")
    exit_ = data.thresholds.get("exit_force_N")
    for ax, run in zip(axes, shown, strict=False):
        sel = data.run == run
        t = data.t[sel]
        step = max(1, int(t.size // 20000))
        ax.plot(t[::step], data.raw_normal_force[sel][::step], color="0.75", lw=0.5,
                label="compensated -Fz (raw)")
        ax.plot(t[::step], data.normal_force[sel][::step], color="C0", lw=1.0,
                label="filtered -Fz")
        first = True
        for t0, t1, r in data.segments:
            if int(r) == run:
                ax.axvspan(t0, t1, color="C2", alpha=0.18, lw=0,
                           label="contact segment" if first else None)
                first = False
        if enter is not None:
            ax.axhline(enter, color="C3", ls="--", lw=0.9, label=f"enter {enter:g} N")
        if exit_ is not None:
            ax.axhline(exit_, color="C1", ls=":", lw=0.9, label=f"exit {exit_:g} N")
        ax.set_ylabel("normal force [N]")
        ax.set_title(f"run {run}", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(loc="upper right", fontsize=7, ncols=3)
    return _png(fig)


def residual_plots(data: FitData, report: Mapping[str, Any]) -> list[str]:
    """PNG data URLs, one per surface: distance histogram and normal deviation."""
    from surfid.fit.local import residuals

    out = []
    for i, fit in enumerate(data.fits):
        inl = np.asarray(fit.inliers, bool)
        d, cos = residuals(fit.model, data.points_base[inl], data.normals_base[inl])
        ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        fig = _figure(9.0, 2.5)
        a1, a2, a3 = fig.subplots(1, 3)
        c = colour(i)
        a1.hist(d * 1e3, bins=40, color=c)
        a1.set_xlabel("orthogonal distance residual [mm]")
        a1.set_ylabel("points")
        a2.hist(ang, bins=40, color=c)
        a2.set_xlabel("normal deviation [deg]")
        t = data.point_time[inl]
        step = max(1, int(t.size // 5000))
        a3.plot(t[::step], ang[::step], ".", ms=1.5, color=c)
        a3.set_xlabel("time [s]")
        a3.set_ylabel("normal deviation [deg]")
        name = report["surfaces"][i]["name"] if i < len(report.get("surfaces", [])) else str(i)
        fig.suptitle(f"{name}: residuals", fontsize=9)
        for a in (a1, a2, a3):
            a.grid(alpha=0.3)
        out.append(_png(fig))
    return out


# --------------------------------------------------------------------------
# tables


def _e(x: Any) -> str:
    return html.escape(str(x))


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
    path = []
    prev = None
    for j in path_idx:
        if prev is not None and (data.run[j] != data.run[prev] or j - prev > 3 * stride + 2):
            path.append(None)
        path.append(np.round(data.tcp_base[j] * 1e3, 2).tolist())
        prev = j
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
        "points": [[*p, int(l)] for p, l in zip(pts.tolist(), lab[idx].tolist(), strict=True)],
        "path": path,
        "surfaces": surfaces,
        "colors": colors,
        "n_points_total": int(data.points_base.shape[0]),
    }


# --------------------------------------------------------------------------
# page

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#222;background:#fafafa}
header{background:#263238;color:#fff;padding:12px 24px}
header h1{margin:0;font-size:20px} header p{margin:4px 0 0;font-size:13px;color:#cfd8dc}
main{padding:8px 24px 40px;max-width:1200px}
h2{font-size:17px;border-bottom:1px solid #ddd;padding-bottom:4px;margin-top:28px}
table{border-collapse:collapse;font-size:13px}
table.summary>tbody>tr>td,table.summary>tbody>tr>th{border-bottom:1px solid #e0e0e0;padding:6px 8px;vertical-align:top;text-align:left}
table.params td{padding:1px 6px;border:none} td.k{color:#555;white-space:nowrap}
table.kv td{padding:2px 8px;border-bottom:1px solid #eee;font-size:12px;word-break:break-all}
.sw{display:inline-block;width:14px;height:14px;border-radius:3px}
.warn{color:#b71c1c} .undet{color:#b71c1c}
img{max-width:100%;background:#fff;border:1px solid #e0e0e0}
#viewer-wrap{position:relative;background:#fff;border:1px solid #ccc;width:100%;max-width:1100px}
#viewer{display:block;width:100%;height:560px;cursor:grab;touch-action:none}
#viewer-ui{font-size:12px;margin:6px 0}
#viewer-ui label{margin-right:14px}
.tag{display:inline-block;font-size:11px;padding:0 5px;border-radius:3px;background:#eceff1}
.tag.repair{background:#fff3e0}.tag.skip,.tag.invalid,.tag.gap{background:#ffebee}.tag.warning{background:#fff8e1}
ul.warnings{font-size:13px} ul.warnings li{margin:3px 0}
.legend span{margin-right:12px;font-size:12px}
"""

_JS = r"""
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("surfid-scene").textContent);
  var canvas = document.getElementById("viewer");
  var ctx = canvas.getContext("2d");
  var show = {points: true, path: true, surfaces: true};
  var state = {yaw: -0.9, pitch: 0.45, zoom: 1.0, panX: 0, panY: 0};
  var initial = JSON.parse(JSON.stringify(state));
  var api = {draws: 0, state: state};
  window.surfidViewer = api;

  // bounding box of everything, for centring and scale
  var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  function grow(p) {
    if (!p) { return; }
    for (var k = 0; k < 3; k++) {
      if (p[k] < lo[k]) { lo[k] = p[k]; }
      if (p[k] > hi[k]) { hi[k] = p[k]; }
    }
  }
  data.points.forEach(grow);
  data.path.forEach(grow);
  data.surfaces.forEach(function (s) { s.lines.forEach(function (l) { l.forEach(grow); }); });
  if (!isFinite(lo[0])) { lo = [-1, -1, -1]; hi = [1, 1, 1]; }
  var centre = [0, 1, 2].map(function (k) { return 0.5 * (lo[k] + hi[k]); });
  var radius = 0.5 * Math.sqrt(Math.pow(hi[0] - lo[0], 2) + Math.pow(hi[1] - lo[1], 2) +
                               Math.pow(hi[2] - lo[2], 2)) || 1;

  function rgb(c, a) {
    return "rgba(" + Math.round(255 * c[0]) + "," + Math.round(255 * c[1]) + "," +
           Math.round(255 * c[2]) + "," + (a === undefined ? 1 : a) + ")";
  }

  // orthographic camera: rotate about base z (yaw), then tilt (pitch); z up on screen
  function basis() {
    var cy = Math.cos(state.yaw), sy = Math.sin(state.yaw);
    var cp = Math.cos(state.pitch), sp = Math.sin(state.pitch);
    var right = [cy, sy, 0];
    var up = [-sy * sp, cy * sp, cp];
    var toward = [sy * cp, -cy * cp, sp];
    return {r: right, u: up, f: toward};
  }

  function size() {
    var dpr = window.devicePixelRatio || 1;
    var w = canvas.clientWidth || 800, h = canvas.clientHeight || 560;
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
      canvas.width = Math.round(w * dpr);
      canvas.height = Math.round(h * dpr);
    }
    return {w: canvas.width, h: canvas.height, dpr: dpr};
  }

  function projector(b, sz) {
    var s = state.zoom * 0.45 * Math.min(sz.w, sz.h) / radius;
    var cx = sz.w / 2 + state.panX * sz.dpr, cy = sz.h / 2 + state.panY * sz.dpr;
    return function (p) {
      var x = p[0] - centre[0], y = p[1] - centre[1], z = p[2] - centre[2];
      return [cx + s * (x * b.r[0] + y * b.r[1] + z * b.r[2]),
              cy - s * (x * b.u[0] + y * b.u[1] + z * b.u[2]),
              x * b.f[0] + y * b.f[1] + z * b.f[2]];
    };
  }

  function drawAxes(b, sz) {
    var o = [48 * sz.dpr, sz.h - 48 * sz.dpr], L = 32 * sz.dpr;
    var names = ["x", "y", "z"], cols = ["#d32f2f", "#388e3c", "#1976d2"];
    ctx.lineWidth = 2 * sz.dpr;
    ctx.font = (11 * sz.dpr) + "px sans-serif";
    for (var k = 0; k < 3; k++) {
      var e = [0, 0, 0];
      e[k] = 1;
      var px = e[0] * b.r[0] + e[1] * b.r[1] + e[2] * b.r[2];
      var py = e[0] * b.u[0] + e[1] * b.u[1] + e[2] * b.u[2];
      ctx.strokeStyle = cols[k];
      ctx.fillStyle = cols[k];
      ctx.beginPath();
      ctx.moveTo(o[0], o[1]);
      ctx.lineTo(o[0] + L * px, o[1] - L * py);
      ctx.stroke();
      ctx.fillText(names[k], o[0] + (L + 6 * sz.dpr) * px - 3 * sz.dpr,
                   o[1] - (L + 6 * sz.dpr) * py + 4 * sz.dpr);
    }
  }

  function draw() {
    var sz = size(), b = basis(), P = projector(b, sz);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, sz.w, sz.h);
    if (show.path && data.path.length) {
      ctx.strokeStyle = "rgba(90,90,90,0.55)";
      ctx.lineWidth = 1 * sz.dpr;
      ctx.beginPath();
      var pen = false;
      for (var i = 0; i < data.path.length; i++) {
        var p = data.path[i];
        if (!p) { pen = false; continue; }
        var q = P(p);
        if (pen) { ctx.lineTo(q[0], q[1]); } else { ctx.moveTo(q[0], q[1]); pen = true; }
      }
      ctx.stroke();
    }
    if (show.points) {
      var proj = data.points.map(function (p) { var q = P(p); q.push(p[3]); return q; });
      proj.sort(function (a, c) { return a[2] - c[2]; });
      var r = 1.6 * sz.dpr;
      for (var j = 0; j < proj.length; j++) {
        var lab = proj[j][3];
        ctx.fillStyle = lab >= 0 ? rgb(data.colors[lab % data.colors.length], 0.85)
                                 : "rgba(120,120,120,0.6)";
        ctx.fillRect(proj[j][0] - r, proj[j][1] - r, 2 * r, 2 * r);
      }
    }
    if (show.surfaces) {
      ctx.lineWidth = 1.2 * sz.dpr;
      data.surfaces.forEach(function (s) {
        ctx.strokeStyle = rgb(s.color, 0.9);
        s.lines.forEach(function (line) {
          ctx.beginPath();
          for (var k = 0; k < line.length; k++) {
            var q = P(line[k]);
            if (k === 0) { ctx.moveTo(q[0], q[1]); } else { ctx.lineTo(q[0], q[1]); }
          }
          ctx.stroke();
        });
      });
    }
    drawAxes(b, sz);
    ctx.fillStyle = "#555";
    ctx.font = (11 * sz.dpr) + "px sans-serif";
    ctx.fillText("yaw " + (state.yaw * 180 / Math.PI).toFixed(0) + "°, pitch " +
                 (state.pitch * 180 / Math.PI).toFixed(0) + "°, zoom " + state.zoom.toFixed(2),
                 10 * sz.dpr, 16 * sz.dpr);
    api.draws += 1;
  }
  api.draw = draw;

  var drag = null;
  canvas.addEventListener("pointerdown", function (ev) {
    drag = {x: ev.clientX, y: ev.clientY, pan: ev.shiftKey || ev.button === 2};
    if (canvas.setPointerCapture) { canvas.setPointerCapture(ev.pointerId); }
    canvas.style.cursor = "grabbing";
  });
  canvas.addEventListener("pointermove", function (ev) {
    if (!drag) { return; }
    var dx = ev.clientX - drag.x, dy = ev.clientY - drag.y;
    drag.x = ev.clientX;
    drag.y = ev.clientY;
    if (drag.pan) {
      state.panX += dx;
      state.panY += dy;
    } else {
      state.yaw -= dx * 0.01;
      state.pitch = Math.max(-1.55, Math.min(1.55, state.pitch + dy * 0.01));
    }
    draw();
  });
  function end() { drag = null; canvas.style.cursor = "grab"; }
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
  canvas.addEventListener("contextmenu", function (ev) { ev.preventDefault(); });
  canvas.addEventListener("wheel", function (ev) {
    ev.preventDefault();
    state.zoom = Math.max(0.05, Math.min(200, state.zoom * Math.exp(-ev.deltaY * 0.0015)));
    draw();
  }, {passive: false});
  canvas.addEventListener("dblclick", function () {
    Object.keys(initial).forEach(function (k) { state[k] = initial[k]; });
    draw();
  });
  ["points", "path", "surfaces"].forEach(function (k) {
    var box = document.getElementById("show-" + k);
    if (box) { box.addEventListener("change", function () { show[k] = box.checked; draw(); }); }
  });
  window.addEventListener("resize", draw);
  draw();
})();
"""


def _script_json(obj: Any) -> str:
    """JSON safe to embed in a <script> element."""
    text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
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
    from surfid.report.schema import json_safe

    inp = report.get("input", {})
    robot = report.get("robot", {})
    payload = report.get("payload", {})
    contact = report.get("contact", {})
    scene = json_safe(viewer_data(data, report))
    legend = "".join(
        f"<span><span class='sw' style='background:rgb"
        f"({int(255 * s['color'][0])},{int(255 * s['color'][1])},{int(255 * s['color'][2])})'>"
        f"</span> {_e(s['name'])}</span>" for s in scene["surfaces"])
    res_imgs = "".join(f"<img alt='residuals of surface {i}' src='{src}'>"
                       for i, src in enumerate(residual_plots(data, report)))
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
<img alt="normal force against time" src="{force_plot(data)}">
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
    """Write :func:`render_html` to ``path`` (UTF-8) and return the path."""
    p = Path(path)
    p.write_text(render_html(report, data), encoding="utf-8")
    return p
