"""Nominal placements of the surfaces and the deviation of the fitted ones from them.

:func:`load_nominal` reads a nominal (CAD or simulation) placement of the
surfaces, :func:`match_nominal` pairs a fitted surface with the nominal one
it probed and :func:`compare_to_nominal` gives its deviation (``docs/fit.md``,
"Work-cell calibration"). Simulator scene files are nominal placements as
they are: they are read with :mod:`surfid.cell.scene_file`.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.cell.convention import frame_axes, pose_delta
from surfid.cell.scene_file import bundled_scenes, load_layout
from surfid.errors import SurfidError
from surfid.fit.primitives import Cylinder, Plane, Primitive, Sphere
from surfid.units import MM

__all__ = [
    "NominalError",
    "NominalSurface",
    "compare_to_nominal",
    "load_nominal",
    "match_nominal",
]


class NominalError(SurfidError, ValueError):
    """A nominal-placement file is invalid (names the file and the key)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class NominalSurface:
    """A surface's nominal (CAD or simulation) placement in the base frame.

    Attributes
    ----------
    name : str
    model : Plane, Cylinder or Sphere
    """

    name: str
    model: Primitive


def _vec(d: Mapping[str, Any], key: str, path: str, where: str) -> NDArray[np.float64] | None:
    """Read ``key_mm`` (mm), ``key_m`` (m) or ``key`` (m) as a 3-vector."""
    for suffix, scale in (("_mm", MM), ("_m", 1.0), ("", 1.0)):
        if key + suffix in d:
            v = d[key + suffix]
            try:
                arr = np.array(v, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError) as err:
                raise NominalError(f"{path}: {where}.{key}{suffix}: expected 3 numbers, "
                                   f"got {v!r}") from err
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise NominalError(f"{path}: {where}.{key}{suffix}: expected 3 finite "
                                   f"numbers, got {v!r}")
            return arr * scale
    return None


def _num(d: Mapping[str, Any], key: str, path: str, where: str) -> float | None:
    for suffix, scale in (("_mm", MM), ("_m", 1.0), ("", 1.0)):
        if key + suffix in d:
            v = d[key + suffix]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise NominalError(f"{path}: {where}.{key}{suffix}: expected a finite "
                                   f"number, got {v!r}")
            return float(v) * scale
    return None


def _nominal_from_table(d: Mapping[str, Any], path: str, where: str) -> Primitive:
    if isinstance(d.get("primitive"), Mapping):  # simulator truth / scene JSON
        d = {**d["primitive"], "name": d.get("name")}
    kind = d.get("kind", d.get("type"))
    try:
        if kind == "plane":
            normal = _vec(d, "normal", path, where)
            if normal is None:
                raise NominalError(f"{path}: {where}.normal: missing (outward normal, 3 numbers)")
            point = _vec(d, "point", path, where)
            if point is not None:
                return Plane.from_point_normal(point, normal)
            off = _num(d, "offset", path, where)
            if off is None:
                raise NominalError(f"{path}: {where}: expected point_mm or offset_mm for a plane")
            return Plane(normal=normal, offset=off)
        if kind == "cylinder":
            ap = _vec(d, "axis_point", path, where)
            ad = _vec(d, "axis_direction", path, where)
            r = _num(d, "radius", path, where)
            if ap is None or ad is None or r is None:
                raise NominalError(f"{path}: {where}: a cylinder needs axis_point_mm, "
                                   "axis_direction and radius_mm")
            return Cylinder(axis_point=ap, axis_direction=ad, radius=r)
        if kind == "sphere":
            c = _vec(d, "center", path, where)
            r = _num(d, "radius", path, where)
            if c is None or r is None:
                raise NominalError(f"{path}: {where}: a sphere needs center_mm and radius_mm")
            return Sphere(center=c, radius=r)
    except ValueError as err:
        if isinstance(err, NominalError):
            raise
        raise NominalError(f"{path}: {where}: {err}") from err
    raise NominalError(f"{path}: {where}.kind: expected 'plane', 'cylinder' or 'sphere', "
                       f"got {kind!r}")


def _tables(data: Any) -> list[Mapping[str, Any]]:
    """Surface tables of a nominal / scene / truth document, in order."""
    if isinstance(data, Mapping):
        for key in ("surface", "surfaces", "nominal", "object", "objects"):
            v = data.get(key)
            if isinstance(v, list):
                return [x for x in v if isinstance(x, Mapping)]
            if isinstance(v, Mapping):
                if "kind" in v or "type" in v:
                    return [v]
                return [dict(x, name=x.get("name", k)) for k, x in v.items()
                        if isinstance(x, Mapping)]
        for key in ("scene", "truth"):
            if isinstance(data.get(key), Mapping):
                return _tables(data[key])
        if "kind" in data or "type" in data:
            return [data]
    if isinstance(data, list):
        return [x for x in data if isinstance(x, Mapping)]
    return []


def load_nominal(path: str | Path, *, robot: Any = None) -> list[NominalSurface]:
    """Read a nominal placement file (TOML, or the simulator's JSON truth file).

    The TOML format (``docs/fit.md``) is a list of ``[[surface]]`` tables,
    each with ``name`` (optional), ``kind`` and the primitive's parameters in
    the base frame; lengths take an ``_mm`` or ``_m`` suffix:

    - plane: ``normal`` (outward, any length), ``point_mm`` or ``offset_mm``;
    - cylinder: ``axis_point_mm``, ``axis_direction``, ``radius_mm``;
    - sphere: ``center_mm``, ``radius_mm``.

    A simulator scene file (``docs/simulator.md``: recognised by its
    ``format_version``, ``[frame]`` or ``[defaults]`` keys, positions possibly
    relative to the start TCP) is read with :func:`surfid.cell.scene_file.load_layout`
    and works as it is; so do the bundled scene names (``"cylinder"`` ...).
    A single ``[surface]`` table, ``[surfaces.NAME]`` tables, a ``[scene]``
    wrapper, and JSON files holding the same keys (as the simulator's
    ``LOG.truth.json``) are accepted too.

    Parameters
    ----------
    path : path-like
        The file, or a bundled simulator scene name.
    robot : RobotModel, optional
        For scene files placed relative to the start TCP (default irb2000).

    Raises
    ------
    NominalError
        On a missing file, bad syntax or a bad key; the message names the
        file and the key.
    """
    p = Path(path)
    if not p.exists() and _is_bundled_scene(str(path)):
        return _from_scene(str(path), robot)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as err:
        raise NominalError(f"{p}: cannot read the nominal file: {err.strerror}") from err
    try:
        if p.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        kind = p.suffix.lstrip(".").upper() or "TOML"
        raise NominalError(f"{p}: not valid {kind}: {err}") from err
    if isinstance(data, Mapping) and p.suffix.lower() != ".json" and (
            {"format_version", "frame", "defaults"} & set(data)):
        return _from_scene(str(p), robot)
    tables = _tables(data)
    if not tables:
        raise NominalError(f"{p}: expected [[surface]] tables with kind = 'plane', "
                           "'cylinder' or 'sphere', found none")
    out = []
    for i, t in enumerate(tables):
        where = f"surface[{i}]"
        name = t.get("name") or f"{t.get('kind', t.get('type', 'surface'))}_{i}"
        name = str(name)
        out.append(NominalSurface(name=name, model=_nominal_from_table(t, str(p), where)))
    return out


def _is_bundled_scene(name: str) -> bool:
    return name in bundled_scenes()


def _from_scene(source: str, robot: Any) -> list[NominalSurface]:
    """Nominal surfaces of a simulator scene (file or bundled name)."""
    try:
        scene = load_layout(source, robot)
    except SurfidError as err:
        raise NominalError(str(err)) from err
    if not scene.surfaces:
        raise NominalError(f"{source}: the scene has no surface")
    return [NominalSurface(name=s.name, model=s.primitive) for s in scene.surfaces]


def _line_angle(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    return float(math.acos(min(1.0, abs(float(a @ b)))))


def _point_line_offset(p, q, d) -> NDArray[np.float64]:
    """Vector from the line (q, d) to point p, perpendicular to the line."""
    w = p - q
    return w - (w @ d) * d


def _probe_point(model: Primitive, centroid: NDArray[np.float64]) -> NDArray[np.float64]:
    return model.project(centroid.reshape(1, 3))[0]


def match_nominal(
    model: Primitive, centroid: ArrayLike, nominals: Sequence[NominalSurface]
) -> NominalSurface | None:
    """The nominal surface of the same kind nearest to the probed region.

    Nearest: smallest absolute signed distance of the fitted surface point
    closest to the probed ``centroid`` [m] from the nominal surface.
    """
    c = np.asarray(centroid, dtype=np.float64).reshape(3)
    point = _probe_point(model, c)
    same = [n for n in nominals if n.model.kind == model.kind]
    if not same:
        return None
    return min(same, key=lambda n: abs(float(n.model.signed_distance(point.reshape(1, 3))[0])))


def compare_to_nominal(
    model: Primitive, points: ArrayLike, nominal: NominalSurface
) -> dict[str, Any]:
    """Deviation of a fitted surface from its nominal placement (SI).

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        Fitted primitive.
    points : array-like, shape (n, 3) or (3,)
        The probed inliers [m] (or their centroid): deviations are measured
        where the surface was probed.
    nominal : NominalSurface
        Of the same kind.

    Returns
    -------
    dict
        Always ``name``, ``kind`` and ``frame_delta`` (the fitted object frame
        relative to the nominal object frame built with the same convention at
        the same probed points: ``position_m`` and axis-angle ``rotation_rad``
        in the nominal frame's axes). Then per kind:

        - plane: ``tilt_rad`` (angle between the normals), ``offset_m``
          (signed distance of the fitted surface at the probed centroid from
          the nominal plane, along the nominal normal) and ``offset_diff_m``
          (difference of the ``n·x = offset`` constants);
        - cylinder: ``tilt_rad`` (angle between the axes), ``axis_shift_m``
          (distance of the fitted axis point nearest the probed centroid from
          the nominal axis), ``axis_shift_vector_m``, ``radius_diff_m``;
        - sphere: ``center_shift_m``, ``center_shift_vector_m``,
          ``radius_diff_m``.

    Examples
    --------
    >>> from surfid.fit.primitives import Plane
    >>> nom = NominalSurface(name="board", model=Plane(normal=[0, 0, 1], offset=0.0))
    >>> fit = Plane(normal=[np.sin(0.01), 0, np.cos(0.01)], offset=0.002)
    >>> d = compare_to_nominal(fit, [[0.0, 0.0, 0.002]], nom)
    >>> round(d["tilt_rad"], 6), round(d["offset_m"], 6)
    (0.01, 0.002)
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    c = p.mean(axis=0)
    nom = nominal.model
    if nom.kind != model.kind:
        raise ValueError(f"nominal: expected a {model.kind}, got a {nom.kind} ({nominal.name!r})")
    f_fit = frame_axes(model, p)
    out: dict[str, Any] = {"name": nominal.name, "kind": model.kind, "nominal": nom.to_dict()}
    if isinstance(model, Plane):
        nn = nom.normal
        flipped = float(nn @ model.normal) < 0.0
        if flipped:
            nom = Plane(normal=-nn, offset=-nom.offset)
            nn = nom.normal
        point = _probe_point(model, c)
        out.update(
            tilt_rad=float(math.acos(float(np.clip(nn @ model.normal, -1.0, 1.0)))),
            offset_m=float(nn @ point - nom.offset),
            offset_diff_m=float(model.offset - nom.offset),
            normal_flipped=flipped,
        )
        f_nom = frame_axes(nom, p, principal=f_fit[:3, 0])
    elif isinstance(model, Cylinder):
        a, b = model.axis_direction, nom.axis_direction
        ap = f_fit[:3, 3]
        shift = _point_line_offset(ap, nom.axis_point, b)
        out.update(
            tilt_rad=_line_angle(a, b),
            axis_shift_m=float(np.linalg.norm(shift)),
            axis_shift_vector_m=shift.tolist(),
            radius_diff_m=float(model.radius - nom.radius),
        )
        f_nom = frame_axes(nom, p)
        if f_nom[:3, 2] @ f_fit[:3, 2] < 0.0:
            f_nom[:3, 1:3] *= -1.0
    else:
        shift = model.center - nom.center
        out.update(
            center_shift_m=float(np.linalg.norm(shift)),
            center_shift_vector_m=shift.tolist(),
            radius_diff_m=float(model.radius - nom.radius),
        )
        f_nom = frame_axes(nom, p)
    delta = pose_delta(f_nom, f_fit)
    out["frame_delta"] = {"position_m": delta[:3].tolist(), "rotation_rad": delta[3:].tolist()}
    return out
