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
