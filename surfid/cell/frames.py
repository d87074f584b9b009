"""Work-cell calibration: object frames of identified surfaces, nominal comparison.

Each identified surface gets an object frame in the robot base frame
(``object2base``, 4×4, REP-103: right-handed, metres), chosen by convention
(``docs/fit.md``):

- plane: z along the outward normal; origin at the centroid of the probed
  points projected onto the plane; x along the principal (largest-variance)
  direction of the probed points in the plane;
- cylinder: z along the axis (sign as in :class:`surfid.fit.primitives.Cylinder`:
  largest component positive); origin at the axis point closest to the probed
  centroid; x from the axis towards the probed centroid;
- sphere: origin at the centre; axes those of the base.

The sign of an in-plane principal direction is fixed so that its largest
base component is positive. Degrees of freedom fixed by the convention rather
than measured (the in-plane position and rotation of a plane, the axial
position and roll of a cylinder, the orientation of a sphere) are *free* and
have no uncertainty (NaN here, ``nan`` in ``cell.toml``, ``null`` in JSON).

The files controllers load are written by :mod:`surfid.cell.files`
(``cell.toml``, ABB RAPID ``wobjdata`` and ``loaddata``, ROS 2 static
transforms). :func:`load_nominal` reads a
nominal (CAD or simulation) placement of the surfaces and
:func:`compare_to_nominal` gives each fitted surface's deviation from it.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.errors import SurfidError
from surfid.fit.primitives import Cylinder, Plane, Primitive, Sphere
from surfid.transforms import quaternion_from_matrix
from surfid.units import MM

__all__ = [
    "CELL_SCHEMA_VERSION",
    "FREE_AXES",
    "NominalError",
    "NominalSurface",
    "ObjectFrame",
    "compare_to_nominal",
    "frame_axes",
    "frames_from_report",
    "load_nominal",
    "match_nominal",
    "object_frame",
    "rotation_vector",
]

CELL_SCHEMA_VERSION = "1.0"
"""Version of the ``cell.toml`` layout (see ``docs/fit.md``)."""

AXES = ("x", "y", "z", "rx", "ry", "rz")
FREE_AXES: dict[str, tuple[str, ...]] = {
    "plane": ("x", "y", "rz"),
    "cylinder": ("z", "rz"),
    "sphere": ("rx", "ry", "rz"),
}
"""Frame degrees of freedom fixed by convention rather than measured, per kind."""


class NominalError(SurfidError, ValueError):
    """A nominal-placement file is invalid (names the file and the key)."""


# --------------------------------------------------------------------------
# frame conventions


def _canonical_sign(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return -v if v[int(np.argmax(np.abs(v)))] < 0.0 else v


def _perpendicular(z: NDArray[np.float64]) -> NDArray[np.float64]:
    k = int(np.argmin(np.abs(z)))
    e = np.zeros(3)
    e[k] = 1.0
    x = e - z[k] * z
    return x / np.linalg.norm(x)


def _frame(origin, x, z) -> NDArray[np.float64]:
    x = x - (x @ z) * z
    x = x / np.linalg.norm(x)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, np.cross(z, x), z, origin
    return out


def _principal_direction(points: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
    c = points - points.mean(axis=0)
    c = c - np.outer(c @ z, z)
    if points.shape[0] < 2 or not np.any(np.abs(c) > 0.0):
        return _perpendicular(z)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    x = vt[0] - (vt[0] @ z) * z
    norm = float(np.linalg.norm(x))
    return _canonical_sign(x / norm) if norm > 1e-12 else _perpendicular(z)


def frame_axes(
    model: Primitive,
    points: ArrayLike,
    *,
    principal: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Object frame (4, 4) of ``model`` by the conventions of the module docstring.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        The identified primitive (base frame, SI).
    points : array-like, shape (n, 3) or (3,)
        Probed points [m] (the inliers) or just their centroid.
    principal : array-like, shape (3,), optional
        In-plane reference direction for a plane's x axis; by default the
        principal direction of ``points``. (Kept fixed when propagating
        uncertainties.)

    Returns
    -------
    object2base : ndarray, shape (4, 4)

    Examples
    --------
    >>> from surfid.fit.primitives import Plane
    >>> pts = [[0.0, 0.0, 0.1], [0.0, 0.2, 0.1], [0.01, 0.1, 0.1]]
    >>> f = frame_axes(Plane(normal=[0, 0, 1], offset=0.1), pts)
    >>> (np.round(f[:3, 0], 2) + 0.0).tolist(), np.round(f[:3, 3], 3).tolist()
    ([0.0, 1.0, 0.0], [0.003, 0.1, 0.1])
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    c = p.mean(axis=0)
    if isinstance(model, Plane):
        z = model.normal
        origin = c - (z @ c - model.offset) * z
        if principal is None:
            x = _principal_direction(p, z)
        else:
            x = np.asarray(principal, dtype=np.float64)
            if abs(float(np.linalg.norm(x - (x @ z) * z))) < 1e-9:
                x = _perpendicular(z)
        return _frame(origin, x, z)
    if isinstance(model, Cylinder):
        z = model.axis_direction
        origin = model.axis_point + ((c - model.axis_point) @ z) * z
        radial = c - origin
        x = radial if np.linalg.norm(radial) > 1e-9 * model.radius else _perpendicular(z)
        return _frame(origin, x / np.linalg.norm(x), z)
    if isinstance(model, Sphere):
        out = np.eye(4)
        out[:3, 3] = model.center
        return out
    raise TypeError(f"model: expected Plane, Cylinder or Sphere, got {type(model).__name__}")


def rotation_vector(r: ArrayLike) -> NDArray[np.float64]:
    """Axis-angle vector [rad] (3,) of a rotation matrix (3, 3).

    Examples
    --------
    >>> c, s = np.cos(0.3), np.sin(0.3)
    >>> np.round(rotation_vector([[c, -s, 0], [s, c, 0], [0, 0, 1]]), 12).tolist()
    [0.0, 0.0, 0.3]
    """
    r = np.asarray(r, dtype=np.float64)
    cos = float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-8:
        return 0.5 * w
    if math.pi - angle < 1e-6:
        # near 180 degrees: axis from the symmetric part
        k = int(np.argmax(np.diag(r)))
        axis = (r[:, k] + np.eye(3)[k]) / math.sqrt(2.0 * (1.0 + r[k, k]))
        return angle * axis
    return angle / (2.0 * math.sin(angle)) * w


# --------------------------------------------------------------------------
# object frames with uncertainty


@dataclass(frozen=True, slots=True, kw_only=True)
class ObjectFrame:
    """An identified object's frame in the robot base frame.

    Attributes
    ----------
    name : str
        Identifier (a valid RAPID / ROS frame name after sanitising).
    kind : str
        ``"plane"``, ``"cylinder"`` or ``"sphere"``.
    object2base : ndarray, shape (4, 4)
        Pose of the object frame in the base frame [m].
    position_stderr : ndarray, shape (3,)
        Standard error of the origin along the object's own x, y, z axes [m];
        NaN where the axis is free (fixed by convention).
    rotation_stderr : ndarray, shape (3,)
        Standard error of small rotations about the object's x, y, z axes
        [rad]; NaN where free.
    free_axes : tuple of str
        Degrees of freedom fixed by convention (``FREE_AXES[kind]``).
    surface : mapping
        The primitive's parameters (``model.to_dict()``, SI).
    source : str
        Where the surface came from (log, session or report path).
    nominal : mapping or None
        Deviation from the nominal placement (:func:`compare_to_nominal`).
    """

    name: str
    kind: str
    object2base: NDArray[np.float64]
    position_stderr: NDArray[np.float64]
    rotation_stderr: NDArray[np.float64]
    free_axes: tuple[str, ...] = ()
    surface: Mapping[str, Any] = field(default_factory=dict)
    source: str = ""
    nominal: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        t = np.array(self.object2base, dtype=np.float64)
        if t.shape != (4, 4):
            raise ValueError(f"object2base: expected shape (4, 4), got {t.shape}")
        for name in ("position_stderr", "rotation_stderr"):
            v = np.array(getattr(self, name), dtype=np.float64)
            if v.shape != (3,):
                raise ValueError(f"{name}: expected shape (3,), got {v.shape}")
            v.setflags(write=False)
            object.__setattr__(self, name, v)
        t.setflags(write=False)
        object.__setattr__(self, "object2base", t)
        object.__setattr__(self, "free_axes", tuple(self.free_axes))
        object.__setattr__(self, "surface", MappingProxyType(dict(self.surface)))

    @property
    def position(self) -> NDArray[np.float64]:
        """Origin in the base frame [m], shape (3,)."""
        return self.object2base[:3, 3].copy()

    @property
    def quaternion_xyzw(self) -> NDArray[np.float64]:
        """Orientation as a unit quaternion ``(x, y, z, w)``, ``w >= 0``."""
        return quaternion_from_matrix(self.object2base[:3, :3])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (SI; NaN as None)."""
        return {
            "name": self.name,
            "kind": self.kind,
            "matrix": self.object2base.tolist(),
            "position_m": self.position.tolist(),
            "quaternion_xyzw": self.quaternion_xyzw.tolist(),
            "position_stderr_m": _nan_to_none(self.position_stderr),
            "rotation_stderr_rad": _nan_to_none(self.rotation_stderr),
            "free_axes": list(self.free_axes),
        }


def _nan_to_none(v) -> list[float | None]:
    return [float(x) if math.isfinite(x) else None for x in np.asarray(v, dtype=float)]


def _pose_delta(ref: NDArray[np.float64], other: NDArray[np.float64]) -> NDArray[np.float64]:
    """(6,) position and rotation of ``other`` relative to ``ref``, in ref's axes."""
    r = ref[:3, :3]
    dp = r.T @ (other[:3, 3] - ref[:3, 3])
    return np.concatenate([dp, rotation_vector(r.T @ other[:3, :3])])


def propagate(jac: NDArray[np.float64], cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """``J C Jᵀ`` where infinite variances of ``C`` stay infinite where they matter.

    Parameters
    ----------
    jac : ndarray, shape (m, k)
    cov : ndarray, shape (k, k)
        May hold ``inf`` for undetermined parameters.

    Returns
    -------
    ndarray, shape (m, m)
    """
    cov = np.asarray(cov, dtype=np.float64)
    bad = ~np.isfinite(np.diag(cov))
    c = np.where(np.isfinite(cov), cov, 0.0)
    out = jac @ c @ jac.T
    if np.any(bad):
        touched = np.any(np.abs(jac[:, bad]) > 1e-9, axis=1)
        out[touched, :] = np.inf
        out[:, touched] = np.inf
    return out


def local_jacobian(func, k: int, step: float = 1e-6) -> NDArray[np.float64]:
    """Central-difference Jacobian (m, k) of ``func(theta)`` at ``theta = 0``."""
    cols = []
    for j in range(k):
        e = np.zeros(k)
        e[j] = step
        cols.append((np.asarray(func(e)) - np.asarray(func(-e))) / (2.0 * step))
    return np.stack(cols, axis=1)


def object_frame(
    model: Primitive,
    points: ArrayLike,
    *,
    name: str = "",
    covariance: ArrayLike | None = None,
    fit_frame: ArrayLike | None = None,
    source: str = "",
) -> ObjectFrame:
    """The object frame of an identified surface, with its uncertainty.

    Parameters
    ----------
    model : Plane, Cylinder or Sphere
        Identified primitive in the base frame [m].
    points : array-like, shape (n, 3)
        The probed inlier points [m].
    name : str, optional
        Frame name; default ``"<kind>"``.
    covariance : array-like, shape (k, k), optional
        Covariance of the local parameters of the fit
        (:attr:`surfid.fit.SurfaceFit.covariance`, order
        ``surfid.fit.PARAM_NAMES[kind]``), relative to ``fit_frame``. Without
        it the standard errors are NaN.
    fit_frame : array-like, shape (4, 4), optional
        Frame of the local parameters (:attr:`surfid.fit.SurfaceFit.frame`).
    source : str, optional
        Provenance recorded in the frame.

    Returns
    -------
    ObjectFrame

    Examples
    --------
    >>> from surfid.fit.primitives import Sphere
    >>> f = object_frame(Sphere(center=[1, 0, 0.5], radius=0.1), [[1, 0, 0.6]], name="ball")
    >>> f.position.tolist(), f.quaternion_xyzw.tolist(), f.free_axes
    ([1.0, 0.0, 0.5], [0.0, 0.0, 0.0, 1.0], ('rx', 'ry', 'rz'))
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    kind = model.kind
    base = frame_axes(model, p)
    pos_se = np.full(3, np.nan)
    rot_se = np.full(3, np.nan)
    if covariance is not None and fit_frame is not None:
        from surfid.fit.local import model_from_local

        cov = np.asarray(covariance, dtype=np.float64)
        ff = np.asarray(fit_frame, dtype=np.float64)
        k = cov.shape[0]
        centroid = p.mean(axis=0)
        principal = base[:3, 0]
        # the fit frame's local parameters are zero at the fitted model only if
        # the model was refined in that frame; express the offset explicitly
        from surfid.fit.local import local_parameters

        theta0 = local_parameters(model, ff)

        def delta(theta):
            m = model_from_local(kind, theta0 + theta, ff)
            f = frame_axes(m, centroid, principal=principal)
            if kind == "cylinder" and f[:3, 2] @ base[:3, 2] < 0.0:
                f[:3, 2] *= -1.0
                f[:3, 1] *= -1.0
            return _pose_delta(base, f)

        cov6 = propagate(local_jacobian(delta, k), cov)
        se = np.sqrt(np.maximum(np.diag(cov6), 0.0))
        pos_se, rot_se = se[:3].copy(), se[3:].copy()
    free = FREE_AXES[kind]
    for ax in free:
        i = AXES.index(ax)
        if i < 3:
            pos_se[i] = np.nan
        else:
            rot_se[i - 3] = np.nan
    return ObjectFrame(
        name=name or kind,
        kind=kind,
        object2base=base,
        position_stderr=pos_se,
        rotation_stderr=rot_se,
        free_axes=free,
        surface=model.to_dict(),
        source=source,
    )


def _none_to_nan(v) -> NDArray[np.float64]:
    return np.array([np.nan if x is None else float(x) for x in v], dtype=np.float64)


def frames_from_report(report: Mapping[str, Any], *, source: str = "") -> list[ObjectFrame]:
    """Object frames stored in a ``report.json`` (``surfaces[i].frame``).

    Parameters
    ----------
    report : mapping
        A parsed ``report.json``.
    source : str, optional
        Provenance; default the report's input path.

    Returns
    -------
    list of ObjectFrame
    """
    out = []
    src = source or str(report.get("input", {}).get("path", ""))
    for s in report.get("surfaces", []):
        fr = s["frame"]
        out.append(ObjectFrame(
            name=fr.get("name") or s.get("name") or s["kind"],
            kind=s["kind"],
            object2base=fr["matrix"],
            position_stderr=_none_to_nan(fr["position_stderr_m"]),
            rotation_stderr=_none_to_nan(fr["rotation_stderr_rad"]),
            free_axes=tuple(fr.get("free_axes", FREE_AXES[s["kind"]])),
            surface=_surface_params(s),
            source=src,
            nominal=s.get("nominal"),
        ))
    return out


def _surface_params(s: Mapping[str, Any]) -> dict[str, Any]:
    kind = s["kind"]
    if kind == "plane":
        return {"kind": kind, "normal": list(s["normal"]), "offset": s["offset_m"]}
    if kind == "cylinder":
        return {"kind": kind, "axis_point": list(s["axis_point_m"]),
                "axis_direction": list(s["axis_direction"]), "radius": s["radius_m"]}
    return {"kind": kind, "center": list(s["center_m"]), "radius": s["radius_m"]}


# --------------------------------------------------------------------------
# nominal placement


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
    relative to the start TCP) is read with :func:`surfid.sim.scene.load_scene`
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
        raise NominalError(f"{p}: not valid {p.suffix.lstrip('.').upper() or 'TOML'}: {err}") from err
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
    try:
        from surfid.sim.scene import bundled_scenes
    except ImportError:  # pragma: no cover - the simulator is optional
        return False
    return name in bundled_scenes()


def _from_scene(source: str, robot: Any) -> list[NominalSurface]:
    """Nominal surfaces of a simulator scene (file or bundled name)."""
    try:
        from surfid.sim.scene import load_scene
    except ImportError as err:  # pragma: no cover
        raise NominalError(f"{source}: looks like a simulator scene, but surfid.sim "
                           "is not available") from err
    try:
        scene = load_scene(source, robot)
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
    delta = _pose_delta(f_nom, f_fit)
    out["frame_delta"] = {"position_m": delta[:3].tolist(), "rotation_rad": delta[3:].tolist()}
    return out
