"""report.html without a browser: self-contained, the right sections, wireframes."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from surfid.fit.primitives import Cylinder, Plane, Sphere
from surfid.report.html import viewer_data, wireframes


def test_page_is_self_contained(fitted):
    result, report, _ = fitted
    text = (result.outdir / "report.html").read_text(encoding="utf-8")
    # no external resource of any kind
    assert not re.search(r"""(src|href)\s*=\s*["'](https?:)?//""", text)
    assert "<script src" not in text and "@import" not in text
    for section in ("Surfaces", "Contact force", "3-D view", "Residuals", "Warnings",
                    "Provenance"):
        assert f"<h2>{section}</h2>" in text
    assert report["input"]["sha256"] in text
    for w in report["warnings"]:
        assert w["message"].split(":")[0].replace("<", "&lt;") in text
    # values ± uncertainty in mm / degrees
    assert "±" in text and "°" in text


def test_scene_json_embedded_and_parsable(fitted):
    result, report, _ = fitted
    text = (result.outdir / "report.html").read_text(encoding="utf-8")
    m = re.search(r'<script type="application/json" id="surfid-scene">(.*?)</script>', text, re.S)
    scene = json.loads(m.group(1))
    assert scene["units"] == "mm"
    assert len(scene["points"]) == min(report["contact"]["n_points"], 4000)
    assert [s["name"] for s in scene["surfaces"]] == [s["name"] for s in report["surfaces"]]
    pts = np.array([p[:3] for p in scene["points"]])
    np.testing.assert_allclose(pts.mean(axis=0) / 1e3, result.data.points_base.mean(axis=0),
                               atol=1e-3)


def test_viewer_data_is_json_safe(fitted):
    result, report, _ = fitted
    json.dumps(viewer_data(result.data, report), allow_nan=False)


@pytest.mark.parametrize("model, pts", [
    (Plane(normal=[0, 0, 1], offset=0.2),
     np.column_stack([np.random.default_rng(0).uniform(-0.1, 0.1, (200, 2)), np.full(200, 0.2)])),
    (Cylinder(axis_point=[0, 0, 0], axis_direction=[1, 0, 0], radius=0.4),
     np.column_stack([np.linspace(-0.1, 0.1, 50), 0.4 * np.cos(np.linspace(-0.3, 0.3, 50)),
                      0.4 * np.sin(np.linspace(-0.3, 0.3, 50))])),
    (Sphere(center=[0, 0, 0], radius=0.1),
     0.1 * np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 0.954], [0.0, 0.3, 0.954], [-0.3, 0.0, 0.954]])),
])
def test_wireframes_lie_on_the_primitive_and_span_the_points(model, pts):
    lines = wireframes(model, pts)
    assert lines
    verts = np.concatenate([np.asarray(ln) for ln in lines])
    np.testing.assert_allclose(model.signed_distance(verts), 0.0, atol=1e-9)
    if isinstance(model, Sphere):  # a cap around the mean direction covering every point
        axis = pts.mean(axis=0) - model.center
        axis /= np.linalg.norm(axis)

        def angles(p):
            u = (p - model.center) / np.linalg.norm(p - model.center, axis=1, keepdims=True)
            return np.arccos(np.clip(u @ axis, -1.0, 1.0))

        assert angles(verts).max() == pytest.approx(angles(pts).max(), abs=1e-6)
        return
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = np.linalg.norm(hi - lo)
    assert np.all(verts >= lo - 0.1 * span) and np.all(verts <= hi + 0.1 * span)


def test_plane_flatness_in_report_json_and_html(fitted):
    result, report, _ = fitted
    [plane] = [s for s in report["surfaces"] if s["kind"] == "plane"]
    flat = plane["flatness"]
    # peak-to-valley and RMS of the inliers' orthogonal residuals from the
    # reported plane n·x = offset
    fit = result.fits[plane["id"]]
    pts = result.data.points_base[np.asarray(fit.inliers, bool)]
    d = pts @ np.asarray(plane["normal"]) - plane["offset_m"]
    assert flat["peak_to_valley_m"] == pytest.approx(np.ptp(d), rel=1e-9)
    assert flat["rms_m"] == pytest.approx(np.sqrt(np.mean(d * d)), rel=1e-9)
    text = (result.outdir / "report.html").read_text(encoding="utf-8")
    assert f"flat to {flat['peak_to_valley_m'] * 1e3:.2f} mm (peak to valley)" in text


# --------------------------------------------------------------------------
# the plots: inline SVG, checked against the arrays they draw


def _svgs(text: str) -> list[str]:
    return re.findall(r'<svg class="plot".*?</svg>', text, re.S)


def _axes(svg: str) -> list[dict]:
    """Every plot box: pixel box, data limits and its series paths."""
    out = []
    for m in re.finditer(r'<g class="axes" data-box="([^"]+)" data-xlim="([^"]+)" '
                         r'data-ylim="([^"]+)">(.*?)<g class="ticklabels"', svg, re.S):
        box = [float(v) for v in m.group(1).split()]
        xlim = [float(v) for v in m.group(2).split()]
        ylim = [float(v) for v in m.group(3).split()]
        series = re.findall(r'<path class="(series[^"]*)" d="([^"]*)"[^>]*?(?:stroke|fill)="'
                            r'(#[0-9a-f]{6})"', m.group(4))
        out.append({"box": box, "xlim": xlim, "ylim": ylim, "series": series})
    return out


def _to_data(ax, px, py):
    x0, y0, x1, y1 = ax["box"]
    (a, b), (c, d) = ax["xlim"], ax["ylim"]
    return a + (px - x0) * (b - a) / (x1 - x0), c + (y1 - py) * (d - c) / (y1 - y0)


def _polyline(d: str) -> np.ndarray:
    return np.array([[float(v) for v in p.split(",")] for p in re.split(r"[ML]", d) if p])


def test_plots_are_inline_svg_not_images(fitted):
    result, report, _ = fitted
    text = (result.outdir / "report.html").read_text(encoding="utf-8")
    assert "<img" not in text and "data:image/png" not in text
    svgs = _svgs(text)
    assert len(svgs) == 1 + len(report["surfaces"])
    force = svgs[0]
    for label in ("normal force [N]", "time [s]", "compensated -Fz (raw)", "filtered -Fz",
                  "contact segment", "run 0"):
        assert label in force
    enter = report["contact"]["thresholds"]["enter_force_N"]
    assert f"enter {enter:g} N" in force
    for svg, s in zip(svgs[1:], report["surfaces"], strict=True):
        for label in ("orthogonal distance residual [mm]", "normal deviation [deg]", "points",
                      "time [s]", f"{s['name']}: residuals"):
            assert label in svg


def test_force_plot_draws_the_filtered_force(fitted):
    result, _report, _ = fitted
    data = result.data
    text = (result.outdir / "report.html").read_text(encoding="utf-8")
    [ax] = _axes(_svgs(text)[0])  # one run
    [(_, d, _)] = [s for s in ax["series"] if s[2] == "#1f77b4"]  # matplotlib's C0
    xy = _polyline(d)
    t, f = _to_data(ax, xy[:, 0], xy[:, 1])
    ok = np.isfinite(data.normal_force)
    tpx = (ax["xlim"][1] - ax["xlim"][0]) / (ax["box"][2] - ax["box"][0])  # s per pixel
    fpx = (ax["ylim"][1] - ax["ylim"][0]) / (ax["box"][3] - ax["box"][1])  # N per pixel
    assert t.min() == pytest.approx(data.t[ok].min(), abs=0.1 * tpx)
    assert t.max() == pytest.approx(data.t[ok].max(), abs=0.1 * tpx)
    assert f.max() == pytest.approx(np.nanmax(data.normal_force), abs=0.1 * fpx)
    assert f.min() == pytest.approx(np.nanmin(data.normal_force), abs=0.1 * fpx)
    # pixel column by pixel column, the line spans what the data spans (the vertices are
    # rounded to 0.1 px, so a sample may land in the neighbouring column)
    col = np.floor((data.t[ok] - ax["xlim"][0]) / tpx).astype(int)
    drawn = np.floor((t - ax["xlim"][0]) / tpx).astype(int)
    y_all = data.normal_force[ok]
    for c in np.unique(col)[::7]:
        near, near_d = np.abs(col - c) <= 1, np.abs(drawn - c) <= 1
        y, yd = y_all[col == c], f[drawn == c]
        assert yd.size >= 1
        assert f[near_d].max() >= y.max() - 0.1 * fpx and f[near_d].min() <= y.min() + 0.1 * fpx
        assert yd.max() <= y_all[near].max() + 0.1 * fpx
        assert yd.min() >= y_all[near].min() - 0.1 * fpx
    assert xy.shape[0] < 4 * (ax["box"][2] - ax["box"][0]) + 8  # thinned to the pixels


def test_residual_histogram_counts_every_inlier(fitted):
    result, report, _ = fitted
    text = (result.outdir / "report.html").read_text(encoding="utf-8")
    for svg, s in zip(_svgs(text)[1:], report["surfaces"], strict=True):
        hist = _axes(svg)[0]
        [(_, d, _)] = [x for x in hist["series"] if "bars" in x[0]]
        bars = re.findall(r"M([-\d.]+),([-\d.]+)V([-\d.]+)H([-\d.]+)V[-\d.]+Z", d)
        assert 0 < len(bars) <= 40
        _, y0 = _to_data(hist, 0.0, np.array([float(b[1]) for b in bars]))
        _, y1 = _to_data(hist, 0.0, np.array([float(b[2]) for b in bars]))
        counts = y1 - y0
        np.testing.assert_allclose(counts, np.round(counts), atol=0.5)
        assert np.round(counts).sum() == s["n_inliers"]
        # the bars span the residuals [mm] of the reported surface
        fit = result.fits[s["id"]]
        pts = result.data.points_base[np.asarray(fit.inliers, bool)]
        assert s["kind"] == "plane"  # the fixture's surface
        dist = pts @ np.asarray(s["normal"]) - s["offset_m"]
        x_lo, _ = _to_data(hist, float(bars[0][0]), 0.0)
        x_hi, _ = _to_data(hist, float(bars[-1][3]), 0.0)
        mm_px = (hist["xlim"][1] - hist["xlim"][0]) / (hist["box"][2] - hist["box"][0])
        assert x_lo == pytest.approx(dist.min() * 1e3, abs=mm_px)
        assert x_hi == pytest.approx(dist.max() * 1e3, abs=mm_px)


def test_envelope_keeps_each_columns_extremes_and_breaks_at_nan():
    from surfid.report.plots import envelope

    rng = np.random.default_rng(5)
    x = np.linspace(0.0, 10.0, 20001)
    y = np.cumsum(rng.normal(size=x.size))
    y[7000:7010] = np.nan
    pieces = envelope(x, y, 0.0, 10.0, 100)
    assert len(pieces) == 2
    assert pieces[0][0][-1] == x[6999] and pieces[1][0][0] == x[7010]
    xs = np.concatenate([p[0] for p in pieces])
    ys = np.concatenate([p[1] for p in pieces])
    assert xs.size < 4 * 100 + 8 and np.all(np.diff(xs) > 0)
    col, kept = np.floor(x * (100 / 10.0)), np.floor(xs * (100 / 10.0))  # pixel columns
    for c in range(100):
        sel = (col == c) & np.isfinite(y)
        assert ys[kept == c].max() == np.max(y[sel]) and ys[kept == c].min() == np.min(y[sel])
    # few samples: all of them
    [(_, sy)] = envelope(x[:50], y[:50], 0.0, 10.0, 100)
    np.testing.assert_array_equal(sy, y[:50])


@pytest.mark.parametrize("lo, hi, ticks", [
    (0.0, 112.0, [0, 20, 40, 60, 80, 100]),
    (0.0, 14.0, [0, 2.5, 5, 7.5, 10, 12.5]),
    (-2.6, 7.9, [-2, 0, 2, 4, 6]),
    (0.0, 1.0, [0, 0.2, 0.4, 0.6, 0.8, 1.0]),
    (-1.37, 1.42, [-1, -0.5, 0, 0.5, 1]),
    (0.0, 0.012, [0, 0.002, 0.004, 0.006, 0.008, 0.01, 0.012]),
    (0.0, 0.0121, [0, 0.0025, 0.005, 0.0075, 0.01]),
])
def test_nice_ticks(lo, hi, ticks):
    from surfid.report.plots import _tick_label, nice_ticks

    got, dec = nice_ticks(lo, hi)
    np.testing.assert_allclose(got, ticks, atol=1e-12)
    labels = [_tick_label(v, dec) for v in got]
    assert [float(v.replace("\u2212", "-")) for v in labels] == pytest.approx(ticks, abs=1e-12)
    assert len(set(labels)) == len(labels)


def test_page_is_deterministic(fitted):
    from surfid.report.html import render_html

    result, report, _ = fitted
    first = render_html(report, result.data)
    assert render_html(report, result.data) == first
    ids = re.findall(r'<clipPath id="([^"]+)"', first)
    assert ids and len(set(ids)) == len(ids)  # unique in the page
