"""The report.json schema: docs file in sync, reports validate, stderr propagation."""

from __future__ import annotations

import copy
import json

import jsonschema
import numpy as np
import pytest

from surfid.report.schema import (
    REPORT_SCHEMA,
    SCHEMA_VERSION,
    ReportSchemaError,
    json_safe,
    schema_json,
    surface_stderr,
    validate_report,
)


def test_docs_schema_file_is_the_schema(repo_dir):
    text = (repo_dir / "docs" / "report.schema.json").read_text(encoding="utf-8")
    assert text == schema_json(), "regenerate docs/report.schema.json from schema_json()"
    jsonschema.Draft202012Validator.check_schema(json.loads(text))


def test_schema_version_is_major_minor():
    assert REPORT_SCHEMA["properties"]["schema_version"]["pattern"] == r"^1\.[0-9]+$"
    assert SCHEMA_VERSION.startswith("1.")


def test_fitted_report_validates(fitted):
    _, report, _ = fitted
    validate_report(report)
    assert report["schema_version"] == SCHEMA_VERSION
    assert len(report["input"]["sha256"]) == 64
    assert report["contact"]["segments"] and all(len(s) == 2 for s in report["contact"]["segments"])
    assert report["contact"]["normals"]["estimator"] == "auto"


def test_every_documented_field_is_in_report_md(repo_dir):
    doc = (repo_dir / "docs" / "report.md").read_text(encoding="utf-8")
    top = REPORT_SCHEMA["properties"]
    for key in top:
        assert f"`{key}`" in doc, f"docs/report.md does not describe {key}"
    for kind in ("plane", "cylinder", "sphere"):
        for key in REPORT_SCHEMA["$defs"][kind]["properties"]:
            assert f"`{key}`" in doc, f"docs/report.md does not describe {kind}.{key}"
        for key in REPORT_SCHEMA["$defs"][kind]["properties"]["stderr"]["properties"]:
            assert f"`stderr.{key}`" in doc, f"docs/report.md does not describe stderr.{key}"
    for key in REPORT_SCHEMA["$defs"]["frame"]["properties"]:
        assert f"`{key}`" in doc


def test_invalid_report_names_the_path(fitted):
    _, report, _ = fitted
    bad = copy.deepcopy(report)
    bad["surfaces"][0]["kind"] = "torus"
    with pytest.raises(ReportSchemaError, match=r"report.json: surfaces/0"):
        validate_report(bad)
    bad = copy.deepcopy(report)
    del bad["input"]["sha256"]
    with pytest.raises(ReportSchemaError, match=r"input: 'sha256' is a required property"):
        validate_report(bad)


def test_json_safe_non_finite_to_null():
    out = json_safe({"a": np.array([1.0, np.nan]), "b": np.float32(2.5), "c": [np.inf]})
    assert out == {"a": [1.0, None], "b": 2.5, "c": [None]}
    json.dumps(out, allow_nan=False)


def test_plane_offset_stderr_includes_the_lever_arm():
    """n·x = offset far from the origin: the tilt error moves the offset by |p| * tilt."""
    from surfid.fit.primitives import Plane

    model = Plane(normal=[0.0, -1.0, 0.0], offset=-1.0)
    centroid = np.array([2.0, 1.0, 0.0])
    frame = model.frame(centroid)
    cov = np.diag([1e-6, 1e-6, 1e-8])  # tilt_x, tilt_y [rad²], offset [m²]
    se = surface_stderr(model, centroid, cov, frame)
    # the offset constant changes by (x_axis · o) tilt_x + (y_axis · o) tilt_y
    o = frame[:3, 3]
    lever = np.hypot(frame[:3, 0] @ o, frame[:3, 1] @ o)
    np.testing.assert_allclose(se["offset_m"], np.sqrt(1e-8 + lever**2 * 1e-6), rtol=1e-5)
    np.testing.assert_allclose(se["normal_angle_rad"], np.sqrt(2e-6), rtol=1e-5)
    # at the centroid only the local offset matters, along the normal
    np.testing.assert_allclose(np.abs(se["point_m"][1]), 1e-4, rtol=1e-4)


def test_undetermined_parameters_become_null():
    from surfid.fit.primitives import Sphere

    model = Sphere(center=[0.0, 0.0, 0.0], radius=0.1)
    cov = np.diag([1e-8, 1e-8, 1e-8, np.inf])
    se = surface_stderr(model, [0.0, 0.0, 0.1], cov, model.frame([[0.0, 0.0, 0.1]]))
    assert np.isinf(se["radius_m"]) and np.isfinite(se["center_m"]).all()
    assert json_safe(se)["radius_m"] is None
