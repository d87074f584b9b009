"""The report's plots as inline SVG: force against time and the residuals of each surface.

Drawn from the arrays behind the report (:class:`surfid.report.FitData`), without
matplotlib: axes with nice ticks, labels in mm and degrees, legends, the contact
segments shaded; long series are thinned to a few samples per pixel column
(:func:`envelope`) so the drawn line covers the same pixels.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from surfid.report import FitData
from surfid.report.mesh import colour


def _e(x: Any) -> str:
    """``x`` as HTML/SVG text (escaped)."""
    return html.escape(str(x))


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
