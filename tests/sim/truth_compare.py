"""Errors of identified surfaces against a simulator truth, computed here from the formulas.

Shared by the end-to-end tests (sample logs and the simulate -> ingest -> fit round
trip). Written from the definitions (distance of a point to a plane, a cylinder, a
sphere; angle between directions), not with :mod:`surfid.fit.primitives` or
:mod:`surfid.cell.frames`, which are what the tests check.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from surfid.sim.accuracy import target_failures


def unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def true_surfaces(truth_path: Path) -> list[dict]:
    """``[{"name", "kind", ...primitive parameters...}]`` from a truth file's scene."""
    scene = json.loads(Path(truth_path).read_text())["scene"]
    return [{"name": s["name"], **s["primitive"]} for s in scene["surfaces"]]


def distance(true: dict, x: np.ndarray) -> np.ndarray:
    """Unsigned distance [m] of points x (n, 3) to a true primitive."""
    x = np.atleast_2d(x)
    if true["kind"] == "plane":
        return np.abs(x @ unit(true["normal"]) - true["offset"])
    if true["kind"] == "cylinder":
        a = unit(true["axis_direction"])
        r = x - np.asarray(true["axis_point"])
        radial = r - np.outer(r @ a, a)
        return np.abs(np.linalg.norm(radial, axis=1) - true["radius"])
    return np.abs(np.linalg.norm(x - np.asarray(true["center"]), axis=1) - true["radius"])


def angle(a, b, *, line: bool = False) -> float:
    c = float(unit(a) @ unit(b))
    return math.acos(min(1.0, abs(c) if line else c))


def errors_from_report(surface: dict, true: dict) -> tuple[dict, dict]:
    """(errors, stderr) of a report.json surface against a true primitive, SI.

    Plane: ``tilt`` of the normal, ``offset`` at the inliers' centroid (distance from
    the true plane of the fitted plane's point nearest the centroid) against the
    position stderr along the normal there. Cylinder: axis ``tilt``, axis ``shift``
    perpendicular to the true axis at the centroid, ``radius``. Sphere: centre
    ``shift``, ``radius``. The stderr mapping uses the names of
    ``surfid.sim.accuracy.STDERR_OF``.
    """
    c = np.asarray(surface["extent"]["centroid_m"])
    se = surface["stderr"]
    kind = true["kind"]
    if kind == "plane":
        n_t, n_f = unit(true["normal"]), unit(surface["normal"])
        foot = c - (c @ n_f - surface["offset_m"]) * n_f  # the fitted plane below c
        return ({"tilt": angle(n_t, n_f), "offset": float(foot @ n_t - true["offset"])},
                {"normal": se["normal_angle_rad"],
                 "offset": surface["frame"]["position_stderr_m"][2]})
    if kind == "cylinder":
        a_t, a_f = unit(true["axis_direction"]), unit(surface["axis_direction"])
        p_t, p_f = np.asarray(true["axis_point"]), np.asarray(surface["axis_point_m"])
        on_t = p_t + ((c - p_t) @ a_t) * a_t
        on_f = p_f + ((c - p_f) @ a_f) * a_f
        d = on_f - on_t
        d -= (d @ a_t) * a_t
        return ({"tilt": angle(a_t, a_f, line=True), "shift": float(np.linalg.norm(d)),
                 "radius": surface["radius_m"] - true["radius"]},
                {"axis": se["axis_angle_rad"], "axis_position": se["axis_position_m"],
                 "radius": se["radius_m"]})
    d = np.asarray(surface["center_m"]) - np.asarray(true["center"])
    return ({"shift": float(np.linalg.norm(d)), "radius": surface["radius_m"] - true["radius"]},
            {"center": float(np.linalg.norm(se["center_m"])), "radius": se["radius_m"]})


def surface_point(surface: dict) -> np.ndarray:
    """The point of a report.json surface nearest its inliers' centroid (on the fit)."""
    c = np.asarray(surface["extent"]["centroid_m"])
    if surface["kind"] == "plane":
        n = unit(surface["normal"])
        return c - (c @ n - surface["offset_m"]) * n
    if surface["kind"] == "cylinder":
        a, p = unit(surface["axis_direction"]), np.asarray(surface["axis_point_m"])
        r = c - p
        radial = r - (r @ a) * a
        return p + (r @ a) * a + surface["radius_m"] * unit(radial)
    centre = np.asarray(surface["center_m"])
    return centre + surface["radius_m"] * unit(c - centre)


def match(surfaces: list[dict], truths: list[dict]) -> tuple[dict, list]:
    """Match each identified surface to the true surface it lies on.

    Returns ``({true index: surface index}, [unmatched or duplicate surface
    indices])``: a surface is unmatched when its point nearest the probed
    centroid (:func:`surface_point`) is more than 3 mm from every true surface,
    a duplicate when its true surface already has a match with more inliers.
    """
    best: dict[int, int] = {}
    extra: list[int] = []
    for k, s in enumerate(surfaces):
        d = [float(distance(t, surface_point(s))[0]) for t in truths]
        j = int(np.argmin(d))
        if d[j] > 3e-3:
            extra.append(k)
        elif j in best:
            keep, drop = ((best[j], k) if surfaces[best[j]]["n_inliers"] >= s["n_inliers"]
                          else (k, best[j]))
            best[j] = keep
            extra.append(drop)
        else:
            best[j] = k
    return best, extra


def assert_recovered(surfaces: list[dict], truths: list[dict]) -> None:
    """Every true surface identified once, with its kind, within the accuracy targets."""
    found, extra = match(surfaces, truths)
    assert not extra, f"spurious surfaces: {[surfaces[k]['kind'] for k in extra]}"
    assert sorted(found) == list(range(len(truths))), "a true surface was not identified"
    for j, k in found.items():
        true, s = truths[j], surfaces[k]
        assert s["kind"] == true["kind"], true["name"]
        err, se = errors_from_report(s, true)
        assert not target_failures(true["kind"], err, se, true.get("radius")), (
            true["name"], err, se)
