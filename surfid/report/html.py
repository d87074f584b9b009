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

import html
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


PLOT_DPI = 96
"""Pixels per inch of the plots' nominal size (a 9-inch plot is 864 px wide)."""

_C = {"C0": "#1f77b4", "C1": "#ff7f0e", "C2": "#2ca02c", "C3": "#d62728", "raw": "#bfbfbf"}
_MINUS = "\u2212"


def _hex(rgb) -> str:
    return "#" + "".join(f"{int(round(255 * float(c))):02x}" for c in rgb[:3])


def _num(v: float) -> str:
    """Pixel coordinate, one decimal (deterministic text)."""
    text = f"{v:.1f}"
    return "0.0" if text == "-0.0" else text


def nice_ticks(lo: float, hi: float, target: int = 6) -> tuple[list[float], int]:
    """Round tick values (1, 2, 2.5 or 5 x 10^k apart) covering ``[lo, hi]``; and decimals."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo], 0
    raw = (hi - lo) / max(target, 1)
    e = math.floor(math.log10(raw))
    m = next(m for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * 10.0**e >= raw * (1 - 1e-9))
    if m == 10.0:
        m, e = 1.0, e + 1
    step = m * 10.0**e
    k0, k1 = math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9)
    decimals = max(0, -e + (1 if m == 2.5 else 0))
    return [k * step for k in range(k0, k1 + 1)], decimals


def _tick_label(v: float, decimals: int) -> str:
    text = f"{v:.{decimals}f}"
    if float(text) == 0.0:
        text = text.lstrip("-")
    return text.replace("-", _MINUS)


def _limits(lo: float, hi: float, margin: float = 0.05) -> tuple[float, float]:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return 0.0, 1.0
    if hi <= lo:
        pad = max(abs(lo) * 0.05, 1e-9)
        return lo - pad, hi + pad
    pad = (hi - lo) * margin
    return lo - pad, hi + pad


def envelope(x: NDArray[np.float64], y: NDArray[np.float64], lo: float, hi: float,
             columns: int) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Polylines of ``y(x)`` that look the same as all samples at ``columns`` pixels.

    Non-finite samples break the line (as matplotlib draws them). Where a piece
    has more than four samples per pixel column, it keeps each column's first,
    lowest, highest and last sample (M4 decimation: the drawn line touches the
    same pixels). ``x`` must increase within each piece.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    idx = np.flatnonzero(np.isfinite(x) & np.isfinite(y))
    if idx.size == 0:
        return []
    pieces = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    scale = columns / (hi - lo) if hi > lo else 0.0
    out = []
    for sel in pieces:
        xs, ys = x[sel], y[sel]
        if xs.size > 4 * columns and scale > 0.0:
            b = np.floor((xs - lo) * scale).astype(np.int64)
            if np.all(np.diff(b) >= 0):
                first = np.flatnonzero(np.r_[True, b[1:] != b[:-1]])
                last = np.r_[first[1:], b.size] - 1
                order = np.lexsort((ys, b))  # by column, then by value
                keep = np.unique(np.concatenate([first, last, order[first], order[last]]))
                xs, ys = xs[keep], ys[keep]
        out.append((xs, ys))
    return out


class _Axes:
    """One plot box of an SVG figure: data limits and the mapping to pixels."""

    def __init__(self, ident: str, box: tuple[float, float, float, float], xlim, ylim) -> None:
        self.ident = ident  # unique in the page (the clip path's id)
        self.x0, self.y0, self.x1, self.y1 = box  # pixels: left, top, right, bottom
        self.xlim = (float(xlim[0]), float(xlim[1]))
        self.ylim = (float(ylim[0]), float(ylim[1]))
        self.parts: list[str] = []
        self.overlay: list[str] = []
        self.legend: list[tuple[str, str, str]] = []  # (label, kind, style)

    def px(self, x) -> NDArray[np.float64]:
        a, b = self.xlim
        return self.x0 + (np.asarray(x, dtype=np.float64) - a) * (self.x1 - self.x0) / (b - a)

    def py(self, y) -> NDArray[np.float64]:
        a, b = self.ylim
        return self.y1 - (np.asarray(y, dtype=np.float64) - a) * (self.y1 - self.y0) / (b - a)

    def _d(self, xs, ys) -> str:
        px = (np.round(self.px(xs), 1) + 0.0).tolist()  # + 0.0: no "-0.0"
        py = (np.round(self.py(ys), 1) + 0.0).tolist()
        pts = [f"{u:.1f},{v:.1f}" for u, v in zip(px, py, strict=True)]
        return "M" + "L".join(pts) if pts else ""

    def line(self, x, y, colour: str, width: float, label: str | None = None,
             dash: str = "") -> None:
        pieces = envelope(x, y, *self.xlim, int(self.x1 - self.x0))
        d = "".join(self._d(xs, ys) for xs, ys in pieces)
        style = f' stroke-dasharray="{dash}"' if dash else ""
        self.parts.append(f'<path class="series" d="{d}" fill="none" stroke="{colour}" '
                          f'stroke-width="{width}" stroke-linejoin="round"{style}/>')
        if label:
            self.legend.append((label, "line", f'stroke="{colour}" stroke-width="{max(width, 1.2)}"'
                                f"{style}"))

    def hline(self, y: float, colour: str, width: float, dash: str, label: str) -> None:
        self.line(np.array(self.xlim), np.array([y, y]), colour, width, label, dash)

    def spans(self, intervals, colour: str, opacity: float, label: str | None) -> None:
        """Shaded x-intervals over the full height."""
        cells = []
        for t0, t1 in intervals:
            a, b = float(self.px(max(t0, self.xlim[0]))), float(self.px(min(t1, self.xlim[1])))
            if b > a:
                cells.append(f"M{_num(a)},{_num(self.y0)}H{_num(b)}V{_num(self.y1)}H{_num(a)}Z")
        if not cells:
            return
        # under the lines, as matplotlib draws patches
        self.parts.insert(0, f'<path class="spans" d="{"".join(cells)}" fill="{colour}" '
                          f'fill-opacity="{opacity}"/>')
        if label:
            self.legend.append((label, "patch", f'fill="{colour}" fill-opacity="{opacity}"'))

    def bars(self, edges, counts, colour: str) -> None:
        """A histogram: one bar per bin from zero."""
        e = np.asarray(edges, dtype=np.float64)
        xs, y0 = self.px(e), float(self.py(0.0))
        ys = self.py(np.asarray(counts, dtype=np.float64))
        cells = [f"M{_num(xs[i])},{_num(y0)}V{_num(ys[i])}H{_num(xs[i + 1])}V{_num(y0)}Z"
                 for i in range(len(counts)) if counts[i] > 0]
        self.parts.append(f'<path class="series bars" d="{"".join(cells)}" fill="{colour}"/>')

    def dots(self, x, y, colour: str, size: float = 1.6) -> None:
        """Markers of ``size`` px, one per distinct half pixel."""
        ok = np.isfinite(x) & np.isfinite(y)
        px = np.round(self.px(np.asarray(x)[ok]) * 2.0) / 2.0
        py = np.round(self.py(np.asarray(y)[ok]) * 2.0) / 2.0
        cells = np.unique(np.stack([px, py], axis=1), axis=0) if px.size else np.zeros((0, 2))
        corner = (np.round(cells - size / 2.0, 1) + 0.0).tolist()
        d = "".join(f"M{u:.1f},{v:.1f}h{size}v{size}h-{size}Z" for u, v in corner)
        self.parts.append(f'<path class="series dots" d="{d}" fill="{colour}"/>')

    def render(self, *, xlabel: str = "", ylabel: str = "", title: str = "",
               title_loc: str = "left", legend_cols: int = 0) -> str:
        x0, y0, x1, y1 = self.x0, self.y0, self.x1, self.y1
        out = [f'<g class="axes" data-box="{_num(x0)} {_num(y0)} {_num(x1)} {_num(y1)}" '
               f'data-xlim="{self.xlim[0]!r} {self.xlim[1]!r}" '
               f'data-ylim="{self.ylim[0]!r} {self.ylim[1]!r}">']
        grid, ticks, labels = [], [], []
        xt, xd = nice_ticks(*self.xlim)
        for v in xt:
            u = _num(float(self.px(v)))
            grid.append(f"M{u},{_num(y0)}V{_num(y1)}")
            ticks.append(f"M{u},{_num(y1)}v4")
            labels.append(f'<text x="{u}" y="{_num(y1 + 15)}" text-anchor="middle">'
                          f"{_tick_label(v, xd)}</text>")
        yt, yd = nice_ticks(*self.ylim)
        for v in yt:
            w = _num(float(self.py(v)))
            grid.append(f"M{_num(x0)},{w}H{_num(x1)}")
            ticks.append(f"M{_num(x0)},{w}h-4")
            labels.append(f'<text x="{_num(x0 - 6)}" y="{_num(float(w) + 3.5)}" '
                          f'text-anchor="end">{_tick_label(v, yd)}</text>')
        clip = f"clip-{self.ident}"
        out.append(f'<clipPath id="{clip}"><rect x="{_num(x0)}" y="{_num(y0)}" '
                   f'width="{_num(x1 - x0)}" height="{_num(y1 - y0)}"/></clipPath>')
        out.append(f'<path class="grid" d="{"".join(grid)}" stroke="#b0b0b0" '
                   'stroke-opacity="0.3" stroke-width="0.8"/>')
        out.append(f'<g clip-path="url(#{clip})">' + "".join(self.parts) + "</g>")
        out.append(f'<rect class="frame" x="{_num(x0)}" y="{_num(y0)}" width="{_num(x1 - x0)}" '
                   f'height="{_num(y1 - y0)}" fill="none" stroke="#000" stroke-width="0.8"/>')
        out.append(f'<path class="ticks" d="{"".join(ticks)}" stroke="#000" stroke-width="0.8"/>')
        out.append('<g class="ticklabels" font-size="10">' + "".join(labels) + "</g>")
        if xlabel:
            out.append(f'<text class="xlabel" x="{_num((x0 + x1) / 2)}" y="{_num(y1 + 31)}" '
                       f'text-anchor="middle">{_e(xlabel)}</text>')
        if ylabel:
            cx, cy = _num(x0 - 44), _num((y0 + y1) / 2)
            out.append(f'<text class="ylabel" x="{cx}" y="{cy}" text-anchor="middle" '
                       f'transform="rotate(-90 {cx} {cy})">{_e(ylabel)}</text>')
        if title:
            anchor, tx = (("start", x0) if title_loc == "left" else ("middle", (x0 + x1) / 2))
            out.append(f'<text class="title" x="{_num(tx)}" y="{_num(y0 - 5)}" font-size="12" '
                       f'text-anchor="{anchor}">{_e(title)}</text>')
        if legend_cols and self.legend:
            out.append(self._legend(legend_cols))
        out.append("</g>")
        return "".join(out)

    def _legend(self, cols: int) -> str:
        col_w, row_h = 150.0, 14.0
        rows = math.ceil(len(self.legend) / cols)
        w = col_w * min(cols, len(self.legend)) + 8
        h = row_h * rows + 6
        lx, ly = self.x1 - w - 6, self.y0 + 6
        out = [f'<g class="legend" font-size="10"><rect x="{_num(lx)}" y="{_num(ly)}" '
               f'width="{_num(w)}" height="{_num(h)}" fill="#fff" fill-opacity="0.85" '
               'stroke="#ccc" stroke-width="0.8" rx="2"/>']
        for k, (label, kind, style) in enumerate(self.legend):
            r, c = divmod(k, cols)
            ex, ey = lx + 6 + c * col_w, ly + 10 + r * row_h
            if kind == "line":
                out.append(f'<path d="M{_num(ex)},{_num(ey)}h22" {style}/>')
            else:
                out.append(f'<rect x="{_num(ex)}" y="{_num(ey - 5)}" width="22" height="9" '
                           f"{style}/>")
            out.append(f'<text x="{_num(ex + 28)}" y="{_num(ey + 3.5)}">{_e(label)}</text>')
        out.append("</g>")
        return "".join(out)


def _svg(width: float, height: float, label: str, body: list[str], title: str = "") -> str:
    head = (f'<svg class="plot" xmlns="http://www.w3.org/2000/svg" role="img" '
            f'aria-label="{_e(label)}" width="{width:.0f}" height="{height:.0f}" '
            f'viewBox="0 0 {width:.0f} {height:.0f}" font-family="sans-serif" font-size="11">'
            f'<rect width="100%" height="100%" fill="#fff"/>')
    if title:
        head += (f'<text class="suptitle" x="{width / 2:.1f}" y="14" text-anchor="middle" '
                 f'font-size="12">{_e(title)}</text>')
    return head + "".join(body) + "</svg>"


def _finite_range(*arrays) -> tuple[float, float]:
    vals = [np.asarray(a, dtype=np.float64).reshape(-1) for a in arrays]
    vals = [v[np.isfinite(v)] for v in vals]
    vals = [v for v in vals if v.size]
    if not vals:
        return math.nan, math.nan
    return min(float(v.min()) for v in vals), max(float(v.max()) for v in vals)


def force_plot(data: FitData) -> str:
    """Inline SVG: normal force against time per run, contacts shaded, thresholds."""
    runs = sorted(set(int(r) for r in np.unique(data.run))) or [0]
    shown = runs[:6]
    width, panel = 9.0 * PLOT_DPI, 2.6 * PLOT_DPI
    enter = data.thresholds.get("enter_force_N")
    exit_ = data.thresholds.get("exit_force_N")
    body = []
    for k, run in enumerate(shown):
        sel = data.run == run
        t = data.t[sel]
        raw, filt = data.raw_normal_force[sel], data.normal_force[sel]
        top = k * panel
        bottom = top + panel - (44 if k == len(shown) - 1 else 22)
        xlim = _limits(*_finite_range(t))
        levels = [v for v in (enter, exit_) if v is not None]
        ylim = _limits(*_finite_range(raw, filt, np.array(levels, dtype=np.float64)))
        ax = _Axes(f"force-{k}", (64.0, top + 22.0, width - 12.0, bottom), xlim, ylim)
        segs = [(t0, t1) for t0, t1, r in data.segments if int(r) == run]
        ax.line(t, raw, _C["raw"], 0.5, "compensated -Fz (raw)")
        ax.line(t, filt, _C["C0"], 1.0, "filtered -Fz")
        ax.spans(segs, _C["C2"], 0.18, "contact segment")
        if enter is not None:
            ax.hline(enter, _C["C3"], 0.9, "4 2", f"enter {enter:g} N")
        if exit_ is not None:
            ax.hline(exit_, _C["C1"], 0.9, "1 2", f"exit {exit_:g} N")
        body.append(ax.render(ylabel="normal force [N]", title=f"run {run}",
                              xlabel="time [s]" if k == len(shown) - 1 else "",
                              legend_cols=3 if k == 0 else 0))
    return _svg(width, panel * len(shown), "normal force against time", body)


def residual_plots(data: FitData, report: Mapping[str, Any]) -> list[str]:
    """Inline SVGs, one per surface: distance histogram and normal deviation."""
    from surfid.fit.local import residuals

    out = []
    width, height = 9.0 * PLOT_DPI, 2.5 * PLOT_DPI
    panel = (width - 24.0) / 3.0
    for i, fit in enumerate(data.fits):
        inl = np.asarray(fit.inliers, bool)
        d, cos = residuals(fit.model, data.points_base[inl], data.normals_base[inl])
        ang = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
        c = _hex(colour(i))
        boxes = [(24.0 + 56.0 + j * panel, 26.0, 24.0 + (j + 1) * panel - 10.0, height - 40.0)
                 for j in range(3)]
        dmm = d * 1e3
        body = []
        for j, values, xlabel in ((0, dmm, "orthogonal distance residual [mm]"),
                                  (1, ang, "normal deviation [deg]")):
            v = values[np.isfinite(values)]
            counts, edges = np.histogram(v, bins=40) if v.size else (np.zeros(40), np.arange(41.0))
            ax = _Axes(f"res{i}-{j}", boxes[j], _limits(float(edges[0]), float(edges[-1])),
                       (0.0, max(float(counts.max()), 1.0) * 1.05))
            ax.bars(edges, counts, c)
            body.append(ax.render(xlabel=xlabel, ylabel="points" if j == 0 else ""))
        t = data.point_time[inl]
        step = max(1, int(t.size // 5000))
        ax = _Axes(f"res{i}-2", boxes[2], _limits(*_finite_range(t)),
                   _limits(*_finite_range(ang)))
        ax.dots(t[::step], ang[::step], c)
        body.append(ax.render(xlabel="time [s]", ylabel="normal deviation [deg]"))
        name = report["surfaces"][i]["name"] if i < len(report.get("surfaces", [])) else str(i)
        out.append(_svg(width, height, f"residuals of surface {i}", body,
                        title=f"{name}: residuals"))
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

_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#222;
background:#fafafa}
header{background:#263238;color:#fff;padding:12px 24px}
header h1{margin:0;font-size:20px} header p{margin:4px 0 0;font-size:13px;color:#cfd8dc}
main{padding:8px 24px 40px;max-width:1200px}
h2{font-size:17px;border-bottom:1px solid #ddd;padding-bottom:4px;margin-top:28px}
table{border-collapse:collapse;font-size:13px}
table.summary>tbody>tr>td,table.summary>tbody>tr>th{border-bottom:1px solid #e0e0e0;
padding:6px 8px;vertical-align:top;text-align:left}
table.params td{padding:1px 6px;border:none} td.k{color:#555;white-space:nowrap}
table.kv td{padding:2px 8px;border-bottom:1px solid #eee;font-size:12px;word-break:break-all}
.sw{display:inline-block;width:14px;height:14px;border-radius:3px}
.warn{color:#b71c1c} .undet{color:#b71c1c}
figure{margin:0 0 8px}
svg.plot{max-width:100%;height:auto;background:#fff;border:1px solid #e0e0e0;display:block}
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
