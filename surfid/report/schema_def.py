"""The JSON Schema (draft 2020-12) of ``report.json``, as a Python dict (:data:`REPORT_SCHEMA`).
"""

from __future__ import annotations

from typing import Any


def _num(desc: str, nullable: bool = False) -> dict[str, Any]:
    return {"type": ["number", "null"] if nullable else "number", "description": desc}


def _vec3(desc: str, nullable: bool = False) -> dict[str, Any]:
    return {"type": "array", "items": {"type": ["number", "null"] if nullable else "number"},
            "minItems": 3, "maxItems": 3, "description": desc}


_STR = {"type": "string"}
_INT0 = {"type": "integer", "minimum": 0}

_NOTE = {
    "type": "object",
    "description": "One repair, skip or doubt met by a processing step.",
    "required": ["kind", "message", "step"],
    "properties": {
        "kind": {"enum": ["repair", "skip", "gap", "invalid", "split", "warning", "info"]},
        "message": _STR,
        "step": _STR,
        "line": {"type": ["integer", "null"]},
        "count": {"type": "integer"},
    },
}

_FRAME = {
    "type": "object",
    "description": "Object frame of the surface in the robot base frame (docs/fit.md).",
    "required": ["name", "matrix", "position_m", "quaternion_xyzw", "position_stderr_m",
                 "rotation_stderr_rad", "free_axes"],
    "properties": {
        "name": _STR,
        "kind": _STR,
        "matrix": {"type": "array", "minItems": 4, "maxItems": 4,
                   "items": {"type": "array", "items": {"type": "number"},
                             "minItems": 4, "maxItems": 4}},
        "position_m": _vec3("origin in the base frame [m]"),
        "quaternion_xyzw": {"type": "array", "items": {"type": "number"},
                            "minItems": 4, "maxItems": 4},
        "position_stderr_m": _vec3("along the object's x, y, z axes [m]; null = free", True),
        "rotation_stderr_rad": _vec3("about the object's x, y, z axes [rad]; null = free", True),
        "free_axes": {"type": "array", "items": {"enum": ["x", "y", "z", "rx", "ry", "rz"]}},
    },
}

_EXTENT = {
    "type": "object",
    "description": "The probed region of the surface (inliers).",
    "required": ["centroid_m", "bbox_min_m", "bbox_max_m"],
    "properties": {
        "centroid_m": _vec3("[m]"),
        "bbox_min_m": _vec3("[m]"),
        "bbox_max_m": _vec3("[m]"),
        "size_x_m": _num("plane: extent along the frame's x axis [m]"),
        "size_y_m": _num("plane: extent along the frame's y axis [m]"),
        "angle_rad": _num("cylinder: probed angle about the axis [rad]"),
        "length_m": _num("cylinder: probed length along the axis [m]"),
        "half_angle_rad": _num("sphere: half-angle of the probed cap [rad]"),
    },
}

_COMMON_SURFACE = {
    "id": _INT0,
    "name": _STR,
    "kind": {"enum": ["plane", "cylinder", "sphere"]},
    "n_inliers": _INT0,
    "rms_m": _num("RMS orthogonal distance of the inliers [m]"),
    "normal_rms_rad": _num("RMS angle between measured and model normals [rad]"),
    "sigma_d_m": _num("distance noise used as weight [m]"),
    "sigma_n_rad": _num("normal noise per axis used as weight [rad]"),
    "bic": _num("robust BIC of the selected model"),
    "stderr_inflation": _num("factor applied to the covariance for correlated residuals"),
    "normals_check": {
        "type": ["object", "null"],
        "description": "consistency test of the normals against the points (docs/fitting.md)",
        "required": ["statistic", "dof", "p_value", "tau", "flagged"],
        "properties": {
            "statistic": _num("chi-square statistic divided by tau"),
            "dof": _INT0,
            "p_value": _num("probability of a larger statistic under consistency"),
            "tau": _num("autocorrelation time of the distance residuals"),
            "alpha": _num("size of the test"),
            "flagged": {"type": "boolean"},
            "sigma_n_factor": _num("factor on sigma_n in the directions tested"),
            "statistic_after": _num("statistic after the down-weighting"),
            "shift": {"type": "object", "additionalProperties": {"type": "number"}},
            "stderr_before": {"type": "object",
                              "additionalProperties": {"type": ["number", "null"]}},
            "systematic": {"type": "boolean"},
        },
    },
    "poorly_determined": {"type": "array", "items": _STR},
    "extent": {"$ref": "#/$defs/extent"},
    "frame": {"$ref": "#/$defs/frame"},
    "local": {"type": "object"},
    "residuals": {"type": "object"},
    "nominal": {"type": ["object", "null"]},
}

_COMMON_REQUIRED = ["id", "name", "kind", "n_inliers", "rms_m", "stderr", "extent",
                    "poorly_determined", "frame"]

_FLATNESS = {
    "type": "object",
    "description": ("Plane: how flat its inliers are, and the best curved alternative that "
                    "was rejected (docs/fitting.md, 'Systematic floor'). Added in 1.2."),
    "required": ["peak_to_valley_m", "rms_m"],
    "properties": {
        "peak_to_valley_m": _num("largest minus smallest orthogonal residual of the inliers "
                                 "[m]", True),
        "rms_m": _num("RMS orthogonal residual of the inliers [m]", True),
        "rejected_kind": {"enum": ["cylinder", "sphere", None]},
        "rejected_radius_m": _num("radius of the rejected curved alternative [m]", True),
        "rejected_sagitta_m": _num("its sagitta over the probed chord [m]", True),
        "floor_m": _num("the systematic floor the sagitta was weighed against [m]", True),
    },
}

_PLANE = {
    "type": "object",
    "required": [*_COMMON_REQUIRED, "normal", "point_m", "offset_m"],
    "properties": {
        **_COMMON_SURFACE,
        "kind": {"const": "plane"},
        "flatness": {"oneOf": [{"type": "null"}, _FLATNESS]},
        "normal": _vec3("unit normal pointing out of the material, towards the tool"),
        "point_m": _vec3("probed centroid projected onto the plane [m]"),
        "offset_m": _num("offset of n·x = offset [m]"),
        "stderr": {
            "type": "object",
            "required": ["normal", "normal_angle_rad", "point_m", "offset_m"],
            "properties": {
                "normal": _vec3("per component", True),
                "normal_angle_rad": _num("RMS angular error of the normal [rad]", True),
                "point_m": _vec3("per base component [m]", True),
                "offset_m": _num("[m]", True),
            },
        },
    },
}

_CYLINDER = {
    "type": "object",
    "required": [*_COMMON_REQUIRED, "axis_point_m", "axis_direction", "radius_m"],
    "properties": {
        **_COMMON_SURFACE,
        "kind": {"const": "cylinder"},
        "axis_point_m": _vec3("axis point closest to the inliers' centroid [m]"),
        "axis_direction": _vec3("unit axis direction (largest component positive)"),
        "radius_m": _num("[m]"),
        "stderr": {
            "type": "object",
            "required": ["axis_direction", "axis_angle_rad", "axis_point_m",
                         "axis_position_m", "radius_m"],
            "properties": {
                "axis_direction": _vec3("per component", True),
                "axis_angle_rad": _num("RMS angular error of the axis [rad]", True),
                "axis_point_m": _vec3("per base component [m]", True),
                "axis_position_m": _num("RMS error of the axis position across it [m]", True),
                "radius_m": _num("[m]", True),
            },
        },
    },
}

_SPHERE = {
    "type": "object",
    "required": [*_COMMON_REQUIRED, "center_m", "radius_m"],
    "properties": {
        **_COMMON_SURFACE,
        "kind": {"const": "sphere"},
        "center_m": _vec3("[m]"),
        "radius_m": _num("[m]"),
        "stderr": {
            "type": "object",
            "required": ["center_m", "radius_m"],
            "properties": {
                "center_m": _vec3("per base component [m]", True),
                "radius_m": _num("[m]", True),
            },
        },
    },
}

REPORT_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "$id": "urn:surfid:report:1",
    "title": "surfid fit report (report.json)",
    "description": ("Surfaces identified by `surfid fit` from one probing log, with "
                    "provenance. SI units, robot base frame. See docs/report.md."),
    "type": "object",
    "required": ["schema_version", "surfid_version", "input", "robot", "payload",
                 "contact", "surfaces", "warnings"],
    "properties": {
        "schema_version": {"type": "string", "pattern": r"^1\.[0-9]+$"},
        "surfid_version": _STR,
        "created_utc": _STR,
        "input": {
            "type": "object",
            "required": ["path", "sha256", "format"],
            "properties": {
                "path": _STR,
                "sha256": {"type": "string", "pattern": "^([0-9a-f]{64})?$"},
                "format": _STR,
                "size_bytes": _INT0,
                "started": {"type": ["string", "null"]},
                "runs": {"type": "array", "items": {"type": "object"}},
            },
        },
        "robot": {
            "type": "object",
            "required": ["name", "description"],
            "properties": {
                "name": _STR,
                "source": _STR,
                "placeholders": {"type": "array", "items": _STR},
                "toml_sha256": _STR,
                "description": {"type": "object"},
            },
        },
        "payload": {
            "type": "object",
            "required": ["mass_kg", "cog_m"],
            "properties": {
                "mass_kg": _num("[kg]"),
                "cog_m": _vec3("centre of gravity in the sensor frame S [m]"),
                "gravity_m_s2": _num("[m/s²]"),
                "frame": _STR,
                "source": _STR,
            },
        },
        "settings": {"type": "object"},
        "wrench": {"type": "object"},
        "contact": {
            "type": "object",
            "required": ["segments", "n_samples"],
            "properties": {
                "segments": {
                    "type": "array",
                    "description": "[t_start, t_end] of each contact [s]",
                    "items": {"type": "array", "items": {"type": "number"},
                              "minItems": 2, "maxItems": 2},
                },
                "segment_runs": {"type": "array", "items": _INT0},
                "n_samples": _INT0,
                "n_in_contact": _INT0,
                "n_used": _INT0,
                "n_points": _INT0,
                "thresholds": {"type": "object"},
                "normals": {
                    "type": "object",
                    "required": ["estimator"],
                    "properties": {
                        "estimator": _STR,
                        "disagreement_rad": {"type": ["object", "null"]},
                    },
                },
            },
        },
        "surfaces": {"type": "array", "items": {"$ref": "#/$defs/surface"}},
        "nominal": {"type": ["object", "null"]},
        "warnings": {"type": "array", "items": {"$ref": "#/$defs/note"}},
        "outputs": {"type": "array", "items": _STR},
        "timing_s": {"type": "object", "additionalProperties": {"type": "number"}},
    },
    "$defs": {
        "note": _NOTE,
        "frame": _FRAME,
        "extent": _EXTENT,
        "plane": _PLANE,
        "cylinder": _CYLINDER,
        "sphere": _SPHERE,
        "surface": {"oneOf": [{"$ref": "#/$defs/plane"}, {"$ref": "#/$defs/cylinder"},
                              {"$ref": "#/$defs/sphere"}]},
    },
}
"""JSON Schema (draft 2020-12) of ``report.json``."""
