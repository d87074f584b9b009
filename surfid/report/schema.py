"""The ``report.json`` schema (JSON Schema draft 2020-12) and the surface entries.

:data:`REPORT_SCHEMA` is the schema of ``report.json``, versioned by
:data:`SCHEMA_VERSION` (``MAJOR.MINOR``: a minor bump only adds optional
fields; anything that changes or removes a field bumps the major). The file
``docs/report.schema.json`` is this dict, written by :func:`schema_json`
(a test checks they agree); every field is described in ``docs/report.md``.

:func:`surface_entry` turns a :class:`surfid.fit.SurfaceFit` into the JSON
entry of one surface: parameters in the base frame (SI), their standard
errors propagated from the fit's covariance, the probed extent and the object
frame (:func:`surfid.cell.frames.object_frame`). Non-finite numbers (undetermined
standard errors) are written as ``null``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.errors import SurfidError
from surfid.fit.primitives import Cylinder, Plane, Primitive, Sphere
from surfid.report.schema_def import (
    REPORT_SCHEMA,
)

__all__ = [
    "REPORT_SCHEMA",
    "SCHEMA_VERSION",
    "ReportSchemaError",
    "json_safe",
    "schema_json",
    "surface_entry",
    "surface_stderr",
    "validate_report",
]

SCHEMA_VERSION = "1.2"
"""Version of the ``report.json`` layout."""


class ReportSchemaError(SurfidError, ValueError):
    """A report does not follow :data:`REPORT_SCHEMA` (names the JSON path)."""


# --------------------------------------------------------------------------
# the schema


def schema_json() -> str:
    """:data:`REPORT_SCHEMA` as the text of ``docs/report.schema.json``."""
    return json.dumps(REPORT_SCHEMA, indent=2, ensure_ascii=False) + "\n"


def validate_report(report: Mapping[str, Any]) -> None:
    """Check ``report`` against :data:`REPORT_SCHEMA` (needs ``jsonschema``).

    Raises
    ------
    ReportSchemaError
        On the first violation, naming its JSON path; or if ``jsonschema`` is
        not installed.
    """
    try:
        import jsonschema
    except ImportError as err:  # pragma: no cover - a test dependency
        raise ReportSchemaError("validating a report needs the jsonschema package "
                                "(pip install jsonschema)") from err
    validator = jsonschema.Draft202012Validator(REPORT_SCHEMA)
    errors = sorted(validator.iter_errors(report), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        where = "/".join(str(p) for p in e.absolute_path) or "(top)"
        raise ReportSchemaError(f"report.json: {where}: {e.message}")


# --------------------------------------------------------------------------
# surface entries


def json_safe(x: Any) -> Any:
    """Numpy values to plain Python, non-finite floats to None, recursively.

    Examples
    --------
    >>> json_safe({"a": np.array([1.0, np.inf]), "b": (np.int64(2),)})
    {'a': [1.0, None], 'b': [2]}
    """
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


def _global_params(model: Primitive, centroid: NDArray[np.float64], ref_axis=None):
    """Flat vector of the reported base-frame parameters of ``model``."""
    if isinstance(model, Plane):
        n = model.normal
        point = centroid - (n @ centroid - model.offset) * n
        return np.concatenate([n, [model.offset], point])
    if isinstance(model, Cylinder):
        a = model.axis_direction
        if ref_axis is not None and a @ ref_axis < 0.0:
            a = -a
        p = model.axis_point + ((centroid - model.axis_point) @ a) * a
        return np.concatenate([a, p, [model.radius]])
    if isinstance(model, Sphere):
        return np.concatenate([model.center, [model.radius]])
    raise TypeError(f"model: expected Plane, Cylinder or Sphere, got {type(model).__name__}")


def surface_stderr(
    model: Primitive,
    centroid: ArrayLike,
    covariance: ArrayLike,
    fit_frame: ArrayLike,
) -> dict[str, Any]:
    """Standard errors of the reported base-frame parameters.

    Propagates the covariance of the fit's local parameters (relative to
    ``fit_frame``) to the reported parameters by a central-difference
    Jacobian: ``C_global = J C_local Jᵀ``. Undetermined local parameters
    (infinite variance) make every parameter that depends on them infinite.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
    centroid : array-like, shape (3,)
        Centroid of the inliers [m] (defines ``point_m`` / ``axis_point_m``).
    covariance : array-like, shape (k, k)
        :attr:`surfid.fit.SurfaceFit.covariance`.
    fit_frame : array-like, shape (4, 4)
        :attr:`surfid.fit.SurfaceFit.frame`.

    Returns
    -------
    dict
        Keys as in the ``stderr`` object of ``docs/report.md`` (inf where
        undetermined).
    """
    from surfid.cell.frames import local_jacobian, propagate
    from surfid.fit.local import local_parameters, model_from_local

    c = np.asarray(centroid, dtype=np.float64).reshape(3)
    cov = np.asarray(covariance, dtype=np.float64)
    frame = np.asarray(fit_frame, dtype=np.float64)
    kind = model.kind
    theta0 = local_parameters(model, frame)
    ref = model.axis_direction if isinstance(model, Cylinder) else None
    g0 = _global_params(model, c, ref)

    def g(theta):
        return _global_params(model_from_local(kind, theta0 + theta, frame), c, ref) - g0

    cg = propagate(local_jacobian(g, cov.shape[0]), cov)
    var = np.diag(cg)
    se = np.sqrt(np.where(np.isfinite(var), np.maximum(var, 0.0), np.inf))
    if kind == "plane":
        return {
            "normal": se[0:3].tolist(),
            "normal_angle_rad": float(np.sqrt(np.sum(var[0:3]))),
            "offset_m": float(se[3]),
            "point_m": se[4:7].tolist(),
        }
    if kind == "cylinder":
        a = g0[0:3]
        cp = cg[3:6, 3:6]
        proj = np.eye(3) - np.outer(a, a)
        return {
            "axis_direction": se[0:3].tolist(),
            "axis_angle_rad": float(np.sqrt(np.sum(var[0:3]))),
            "axis_point_m": se[3:6].tolist(),
            "axis_position_m": float(np.sqrt(max(float(np.trace(proj @ cp @ proj)), 0.0)))
            if np.all(np.isfinite(cp)) else math.inf,
            "radius_m": float(se[6]),
        }
    return {"center_m": se[0:3].tolist(), "radius_m": float(se[3])}


def _extent(fit, points: NDArray[np.float64]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "centroid_m": points.mean(axis=0).tolist(),
        "bbox_min_m": points.min(axis=0).tolist(),
        "bbox_max_m": points.max(axis=0).tolist(),
    }
    rename = {"size_x": "size_x_m", "size_y": "size_y_m", "angle": "angle_rad",
              "length": "length_m", "half_angle": "half_angle_rad"}
    for k, v in dict(fit.extent).items():
        out[rename.get(k, k)] = float(v)
    return out


def orient_plane_to_tool(model: Plane, points: ArrayLike,
                         tool_points: ArrayLike) -> tuple[Plane, bool]:
    """Flip a plane's normal if the tool (tip-ball centres) lies behind it.

    Returns the plane whose normal points towards the mean of
    ``tool_points`` and whether it was flipped.
    """
    t = np.asarray(tool_points, dtype=np.float64).reshape(-1, 3)
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    side = float(np.mean((t - p.mean(axis=0)) @ model.normal)) if t.size else 1.0
    if side < 0.0:
        return Plane(normal=-model.normal, offset=-model.offset), True
    return model, False


def surface_entry(
    fit: Any,
    points: ArrayLike,
    normals: ArrayLike | None = None,
    *,
    index: int = 0,
    name: str | None = None,
    nominal: Mapping[str, Any] | None = None,
    source: str = "",
) -> dict[str, Any]:
    """The ``report.json`` entry of one fitted surface (:func:`surface_record`'s entry)."""
    entry, _ = surface_record(fit, points, normals, index=index, name=name, nominal=nominal,
                              source=source)
    return entry


def surface_record(
    fit: Any,
    points: ArrayLike,
    normals: ArrayLike | None = None,
    *,
    index: int = 0,
    name: str | None = None,
    nominal: Mapping[str, Any] | None = None,
    source: str = "",
) -> tuple[dict[str, Any], Any]:
    """The ``report.json`` entry of one fitted surface, and its object frame.

    Parameters
    ----------
    fit : surfid.fit.SurfaceFit
    points : array-like, shape (n, 3)
        All contact points [m]; ``fit.inliers`` selects the surface's.
    normals : array-like, shape (n, 3), optional
        The measured normals, for the residual summary.
    index : int
        Position in the report's ``surfaces`` list.
    name : str, optional
        Default ``"<kind>_<index>"``.
    nominal : mapping, optional
        Deviation from the nominal (:func:`surfid.cell.frames.compare_to_nominal`).
    source : str, optional
        Provenance for the object frame.

    Returns
    -------
    entry : dict
        JSON-ready (non-finite values as None).
    frame : surfid.cell.frames.ObjectFrame
        The object frame (``entry["frame"]`` is its ``to_dict``), built once.
    """
    from surfid.cell.frames import object_frame
    from surfid.fit.local import residuals

    x = np.asarray(points, dtype=np.float64)
    inl = np.asarray(fit.inliers, dtype=bool)
    xi = x[inl]
    model = fit.model
    centroid = xi.mean(axis=0)
    name = name or f"{model.kind}_{index}"
    entry: dict[str, Any] = {
        "id": int(index),
        "name": name,
        "kind": model.kind,
        "n_inliers": int(fit.n_inliers),
        "rms_m": float(fit.rms_m),
        "normal_rms_rad": float(fit.normal_rms_rad),
        "sigma_d_m": float(fit.sigma_d),
        "sigma_n_rad": float(fit.sigma_n),
        "bic": float(fit.bic),
    }
    if isinstance(model, Plane):
        point = centroid - (model.normal @ centroid - model.offset) * model.normal
        entry.update(normal=model.normal.tolist(), point_m=point.tolist(),
                     offset_m=float(model.offset))
        flat = getattr(fit, "flatness", None)
        if flat is None:
            from surfid.fit.result import flatness_of

            flat = flatness_of(model, xi)
        entry["flatness"] = flat.to_dict()
    elif isinstance(model, Cylinder):
        a = model.axis_direction
        p = model.axis_point + ((centroid - model.axis_point) @ a) * a
        entry.update(axis_point_m=p.tolist(), axis_direction=a.tolist(),
                     radius_m=float(model.radius))
    else:
        entry.update(center_m=model.center.tolist(), radius_m=float(model.radius))
    entry["stderr"] = surface_stderr(model, centroid, fit.covariance, fit.frame)
    entry["extent"] = _extent(fit, xi)
    entry["poorly_determined"] = list(fit.poorly_determined)
    check = getattr(fit, "normals_check", None)
    entry["normals_check"] = None if check is None else check.to_dict()
    frame = object_frame(model, xi, name=name, covariance=fit.covariance,
                         fit_frame=fit.frame, source=source)
    entry["frame"] = frame.to_dict()
    entry["local"] = {
        "param_names": list(fit.param_names),
        "stderr": dict(fit.stderr),
        "covariance": np.asarray(fit.covariance).tolist(),
        "frame": np.asarray(fit.frame).tolist(),
    }
    if normals is not None:
        d, cos = residuals(model, xi, np.asarray(normals, dtype=np.float64)[inl])
        ang = np.arccos(np.clip(cos, -1.0, 1.0))
        entry["residuals"] = {
            "distance_m": {"mean": float(np.mean(d)), "std": float(np.std(d)),
                           "p95_abs": float(np.percentile(np.abs(d), 95)),
                           "max_abs": float(np.max(np.abs(d)))},
            "normal_angle_rad": {"median": float(np.median(ang)),
                                 "p95": float(np.percentile(ang, 95)),
                                 "max": float(np.max(ang))},
        }
    entry["nominal"] = None if nominal is None else dict(nominal)
    return json_safe(entry), frame
