"""Scene files: surfaces placed in the work cell, read from TOML.

The format (``docs/simulator.md``) places bounded planes, cylinders and
spheres in the robot base frame or relative to the start TCP (the unloaded
tip-ball centre at a start pose, which depends on the tool length), with
their contact stiffness, friction and bounds. It is read here, in the cell
stage, because a scene file is also a nominal placement
(:func:`surfid.cell.nominal.load_nominal`); the simulator
(:mod:`surfid.sim.scene`) builds its scenes with the same reader. The thesis
scenes ``plane``, ``cylinder``, ``sphere`` and ``multi`` ship as package data
in ``surfid/sim/data`` (read as files: this module imports nothing of the
simulator). Everything is in SI inside; the files use ``_mm`` and ``_deg``
keys.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from os import PathLike
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.errors import SurfidError
from surfid.fit.primitives import Cylinder, Plane, Primitive, Sphere, primitive_from_dict
from surfid.units import DEG, MM, N_PER_MM

__all__ = [
    "DEFAULT_FRICTION",
    "DEFAULT_STIFFNESS",
    "THESIS_START_DEG",
    "AxialBounds",
    "Bounds",
    "CapBounds",
    "PlacedSurface",
    "RectBounds",
    "SceneFileError",
    "SceneLayout",
    "bounds_from_dict",
    "bundled_scenes",
    "layout_from_toml",
    "load_layout",
    "start_tcp_position",
]

THESIS_START_DEG = (0.0, 0.0, 0.0, 90.0, 90.0, 0.0)
"""The thesis' start pose q = (0, 0, 0, 90°, 90°, 0) [deg] (section 6.2)."""

DEFAULT_STIFFNESS = 1.0e6
"""Default contact stiffness of a surface [N/m] (1000 N/mm: a hard board
under a 1 mm ball; 4 N then penetrates 4 µm)."""

DEFAULT_FRICTION = 0.1
"""Default Coulomb friction coefficient (felt pen on a whiteboard)."""


class SceneFileError(SurfidError, ValueError):
    """A scene file is invalid; the message names the file and the key."""

    def __init__(self, message: str, *, path: str | None = None, key: str | None = None):
        self.path = path
        self.key = key
        prefix = ": ".join(x for x in (path, key) if x)
        super().__init__(f"{prefix}: {message}" if prefix else message)


# --------------------------------------------------------------------------
# bounds


def _unit3(v: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.array(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {np.shape(v)}")
    n = float(np.linalg.norm(a))
    if n < 1e-12:
        raise ValueError(f"{name}: expected a non-zero vector")
    a = a / n
    a.setflags(write=False)
    return a


def _vec3(v: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.array(v, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {np.shape(v)}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, slots=True, kw_only=True)
class RectBounds:
    """A rectangle on a plane: ``|(x - center)·u| <= half_size[0]``, same for v.

    Attributes
    ----------
    center : ndarray, shape (3,)
        Centre of the rectangle [m] (projected onto the plane by the surface).
    u_axis : ndarray, shape (3,)
        First in-plane axis (made perpendicular to the normal by the surface).
    half_size : tuple of float
        Half extents along u and v = normal x u [m].
    """

    center: NDArray[np.float64]
    u_axis: NDArray[np.float64]
    half_size: tuple[float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3(self.center, "center"))
        object.__setattr__(self, "u_axis", _unit3(self.u_axis, "u_axis"))
        hs = tuple(float(x) for x in self.half_size)
        if len(hs) != 2 or not all(math.isfinite(x) and x > 0 for x in hs):
            raise ValueError(f"half_size: expected two positive numbers, got {self.half_size!r}")
        object.__setattr__(self, "half_size", hs)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready SI description."""
        return {"kind": "rectangle", "center": self.center.tolist(),
                "u_axis": self.u_axis.tolist(), "half_size": list(self.half_size)}


@dataclass(frozen=True, slots=True, kw_only=True)
class AxialBounds:
    """A length of a cylinder: ``|(x - center)·axis| <= half_length``.

    Attributes
    ----------
    center : ndarray, shape (3,)
        A point whose axial position is the middle of the length [m].
    half_length : float
        [m].
    """

    center: NDArray[np.float64]
    half_length: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3(self.center, "center"))
        hl = float(self.half_length)
        if not (math.isfinite(hl) and hl > 0):
            raise ValueError(f"half_length: expected a positive number, got {self.half_length!r}")
        object.__setattr__(self, "half_length", hl)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready SI description."""
        return {"kind": "axial", "center": self.center.tolist(), "half_length": self.half_length}


@dataclass(frozen=True, slots=True, kw_only=True)
class CapBounds:
    """A cap of a sphere: directions within ``half_angle`` of ``axis``.

    Attributes
    ----------
    axis : ndarray, shape (3,)
        Unit direction from the centre to the middle of the cap.
    half_angle : float
        [rad], in (0, pi].
    """

    axis: NDArray[np.float64]
    half_angle: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _unit3(self.axis, "axis"))
        a = float(self.half_angle)
        if not (0 < a <= math.pi):
            raise ValueError(f"half_angle: expected a value in (0, pi], got {self.half_angle!r}")
        object.__setattr__(self, "half_angle", a)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready SI description."""
        return {"kind": "cap", "axis": self.axis.tolist(), "half_angle": self.half_angle}


Bounds = RectBounds | AxialBounds | CapBounds
_BOUNDS_FOR = {"plane": RectBounds, "cylinder": AxialBounds, "sphere": CapBounds}


def bounds_from_dict(d: Mapping[str, Any]) -> Bounds:
    """Inverse of the bounds' ``to_dict``."""
    kind = d.get("kind")
    if kind == "rectangle":
        return RectBounds(center=d["center"], u_axis=d["u_axis"], half_size=tuple(d["half_size"]))
    if kind == "axial":
        return AxialBounds(center=d["center"], half_length=d["half_length"])
    if kind == "cap":
        return CapBounds(axis=d["axis"], half_angle=d["half_angle"])
    raise ValueError(f"bounds kind: expected rectangle, axial or cap, got {kind!r}")


# --------------------------------------------------------------------------
# surfaces


@dataclass(frozen=True, slots=True, kw_only=True)
class PlacedSurface:
    """One surface of a scene file: a primitive, its contact properties and bounds.

    What a scene file says about a surface, validated (the simulator's
    :class:`surfid.sim.scene.SceneSurface` adds the contact queries).

    Attributes
    ----------
    name : str
    primitive : Plane, Cylinder or Sphere
        The true shape (:mod:`surfid.fit.primitives`), normals pointing out of the
        material.
    stiffness : float
        Contact stiffness [N/m] (in series with the pen's spring).
    friction : float
        Coulomb friction coefficient (>= 0).
    bounds : RectBounds, AxialBounds, CapBounds or None
        Where the surface exists (None: unbounded).
    """

    name: str
    primitive: Primitive
    stiffness: float = DEFAULT_STIFFNESS
    friction: float = DEFAULT_FRICTION
    bounds: Bounds | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.primitive, (Plane, Cylinder, Sphere)):
            raise ValueError(f"primitive: expected a Plane, Cylinder or Sphere, "
                             f"got {type(self.primitive).__name__}")
        k = float(self.stiffness)
        if not (math.isfinite(k) and k > 0):
            raise ValueError(
                f"stiffness: expected a positive number [N/m], got {self.stiffness!r}")
        mu = float(self.friction)
        if not (math.isfinite(mu) and mu >= 0):
            raise ValueError(f"friction: expected a non-negative number, got {self.friction!r}")
        object.__setattr__(self, "stiffness", k)
        object.__setattr__(self, "friction", mu)
        b = self.bounds
        if b is not None:
            want = _BOUNDS_FOR[self.primitive.kind]
            if not isinstance(b, want):
                raise ValueError(f"bounds: a {self.primitive.kind} takes {want.__name__}, "
                                 f"got {type(b).__name__}")
            if isinstance(b, AxialBounds):
                d = self.primitive.axis_direction
                a0 = self.primitive.axis_point
                c = a0 + ((b.center - a0) @ d) * d
                object.__setattr__(self, "bounds",
                                   AxialBounds(center=c, half_length=b.half_length))
            if isinstance(b, RectBounds):
                n = self.primitive.normal
                u = b.u_axis - (b.u_axis @ n) * n
                if np.linalg.norm(u) < 1e-9:
                    raise ValueError("bounds.u_axis: must not be parallel to the plane normal")
                c = b.center - (n @ b.center - self.primitive.offset) * n
                object.__setattr__(self, "bounds", RectBounds(
                    center=c, u_axis=u, half_size=b.half_size))

    @property
    def kind(self) -> str:
        """``"plane"``, ``"cylinder"`` or ``"sphere"``."""
        return self.primitive.kind

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready SI description (the primitive's own ``to_dict`` inside)."""
        return {
            "name": self.name,
            "primitive": self.primitive.to_dict(),
            "stiffness": self.stiffness,
            "friction": self.friction,
            "bounds": None if self.bounds is None else self.bounds.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> PlacedSurface:
        """Inverse of :meth:`to_dict`."""
        b = d.get("bounds")
        return cls(
            name=str(d["name"]),
            primitive=primitive_from_dict(d["primitive"]),
            stiffness=float(d.get("stiffness", DEFAULT_STIFFNESS)),
            friction=float(d.get("friction", DEFAULT_FRICTION)),
            bounds=None if b is None else bounds_from_dict(b),
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class SceneLayout:
    """The surfaces of a scene file, in the base frame [m].

    The simulator's :class:`surfid.sim.scene.Scene` adds the distance queries.

    Attributes
    ----------
    name : str
    surfaces : tuple of PlacedSurface
        May be empty (free air, e.g. a payload sweep).
    description : str
    source : str
        File or bundled name it was read from.
    """

    name: str
    surfaces: tuple[PlacedSurface, ...] = ()
    description: str = ""
    source: str = ""

    surface_type: ClassVar[type[PlacedSurface]] = PlacedSurface
    """Class of the surfaces :func:`layout_from_toml` and :meth:`from_dict` build."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "surfaces", tuple(self.surfaces))
        names = [s.name for s in self.surfaces]
        if len(set(names)) != len(names):
            raise ValueError(f"surfaces: names must be unique, got {names}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready SI description."""
        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "surfaces": [s.to_dict() for s in self.surfaces],
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SceneLayout:
        """Inverse of :meth:`to_dict`."""
        return cls(
            name=str(d["name"]),
            description=str(d.get("description", "")),
            source=str(d.get("source", "")),
            surfaces=tuple(cls.surface_type.from_dict(s) for s in d.get("surfaces", ())),
        )


# --------------------------------------------------------------------------
# TOML files

_TOP_KEYS = {"format_version", "name", "description", "frame", "defaults", "surface"}
_FRAME_KEYS = {"origin", "start_joints_deg"}
_DEFAULT_KEYS = {"stiffness_N_per_mm", "stiffness_N_per_m", "friction"}
_COMMON_KEYS = {"name", "kind", "stiffness_N_per_mm", "stiffness_N_per_m", "friction", "bounds"}
_KIND_KEYS = {
    "plane": {"point_mm", "normal"},
    "cylinder": {"axis_point_mm", "axis_direction", "radius_mm"},
    "sphere": {"center_mm", "radius_mm"},
}
_BOUND_KEYS = {
    "plane": {"center_mm", "u_axis", "size_mm"},
    "cylinder": {"center_mm", "length_mm"},
    "sphere": {"cap_axis", "cap_half_angle_deg"},
}


def _bundled_dir():
    # package data of the simulator, read as files: nothing of surfid.sim is imported
    return resources.files("surfid").joinpath("sim", "data")


def bundled_scenes() -> tuple[str, ...]:
    """Names of the scenes shipped in ``surfid/sim/data``.

    Examples
    --------
    >>> bundled_scenes()
    ('cylinder', 'multi', 'plane', 'smallcap_cylinder', 'smallcap_sphere', 'sphere')
    """
    files = _bundled_dir()
    return tuple(sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml")))


def start_tcp_position(robot, start_joints: ArrayLike) -> NDArray[np.float64]:
    """Position [m] of the unloaded tip-ball centre at ``start_joints`` [rad]."""
    from surfid.robot import forward_kinematics

    return forward_kinematics(robot, np.asarray(start_joints, dtype=np.float64), "tcp")[:3, 3]


def load_layout(source: str | PathLike[str], robot=None, *,
                scene_type: type[SceneLayout] = SceneLayout) -> SceneLayout:
    """Read a scene: a bundled name (``"plane"``, ...) or a TOML file.

    Parameters
    ----------
    source : str or path-like
        Bundled scene name (see :func:`bundled_scenes`) or path to a TOML file.
    robot : RobotModel, optional
        Needed for scenes given relative to the start TCP
        (``frame.origin = "start_tcp"``), which depends on the tool length;
        default: the bundled ``irb2000``.
    scene_type : type, optional
        :class:`SceneLayout` or a subclass (the simulator's ``Scene``).

    Returns
    -------
    SceneLayout
        Of ``scene_type``, in base coordinates [m].

    Raises
    ------
    SceneFileError
        Unknown name, unreadable file, bad TOML, unknown or missing key,
        bad value; the message names the file and the key.

    Examples
    --------
    The thesis plane (simplan.m) passes through the start TCP + (100, 100, 0) mm:

    >>> scene = load_layout("plane")
    >>> plane = scene.surfaces[0].primitive
    >>> (plane.normal.round(6) + 0.0).tolist()
    [-0.707107, -0.707107, 0.0]
    >>> round(float(plane.signed_distance([[0.85, 0.33, 1.585]])[0]) * 1000, 3)
    141.421
    """
    src = str(source)
    if src in bundled_scenes():
        text = _bundled_dir().joinpath(f"{src}.toml").read_text("utf-8")
        label = src
    else:
        path = Path(src)
        if path.suffix.lower() != ".toml" and not path.exists():
            raise SceneFileError(
                f"unknown scene {src!r}: expected one of {', '.join(bundled_scenes())} "
                "or a .toml file")
        try:
            text = path.read_text("utf-8")
        except OSError as err:
            raise SceneFileError(f"cannot read the file: {err.strerror or err}",
                                 path=src) from err
        label = src
    return layout_from_toml(text, label, robot, scene_type=scene_type)


def _num_list(tab: Mapping, key: str, n: int, label: str, where: str) -> list[float]:
    v = tab.get(key)
    if (not isinstance(v, list) or len(v) != n
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
        raise SceneFileError(f"expected {n} numbers, got {v!r}", path=label, key=f"{where}.{key}")
    return [float(x) for x in v]


def _num(tab: Mapping, key: str, label: str, where: str, default: float | None = None) -> float:
    v = tab.get(key, default)
    if v is None:
        raise SceneFileError("missing (expected a number)", path=label, key=f"{where}.{key}")
    if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
        raise SceneFileError(f"expected a number, got {v!r}", path=label, key=f"{where}.{key}")
    return float(v)


def _stiffness(tab: Mapping, label: str, where: str, default: float) -> float:
    """``stiffness_N_per_mm`` or ``stiffness_N_per_m`` (not both) [N/m]."""
    if "stiffness_N_per_mm" in tab and "stiffness_N_per_m" in tab:
        raise SceneFileError("give stiffness_N_per_mm or stiffness_N_per_m, not both",
                             path=label, key=f"{where}.stiffness_N_per_m")
    if "stiffness_N_per_m" in tab:
        return _num(tab, "stiffness_N_per_m", label, where)
    return _num(tab, "stiffness_N_per_mm", label, where, default / N_PER_MM) * N_PER_MM


def _check_keys(tab: Mapping, allowed: set[str], label: str, where: str) -> None:
    extra = sorted(set(tab) - allowed)
    if extra:
        raise SceneFileError(f"unknown key (expected one of {', '.join(sorted(allowed))})",
                             path=label, key=f"{where}.{extra[0]}" if where else extra[0])


def layout_from_toml(text: str, label: str = "<string>", robot=None, *,
                     scene_type: type[SceneLayout] = SceneLayout) -> SceneLayout:
    """Parse a scene TOML text (see :func:`load_layout`)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneFileError(f"invalid TOML: {err}", path=label) from err
    _check_keys(doc, _TOP_KEYS, label, "")
    if doc.get("format_version", 1) != 1:
        raise SceneFileError(f"expected 1, got {doc.get('format_version')!r}",
                             path=label, key="format_version")
    frame = doc.get("frame", {})
    _check_keys(frame, _FRAME_KEYS, label, "frame")
    origin_kind = frame.get("origin", "base")
    if origin_kind == "base":
        origin = np.zeros(3)
    elif origin_kind == "start_tcp":
        if robot is None:
            from surfid.robot import load_robot

            robot = load_robot("irb2000")
        start = _num_list(frame, "start_joints_deg", 6, label, "frame") \
            if "start_joints_deg" in frame else list(THESIS_START_DEG)
        origin = start_tcp_position(robot, np.radians(start))
    else:
        raise SceneFileError(f"expected 'base' or 'start_tcp', got {origin_kind!r}",
                             path=label, key="frame.origin")
    defaults = doc.get("defaults", {})
    _check_keys(defaults, _DEFAULT_KEYS, label, "defaults")
    k_def = _stiffness(defaults, label, "defaults", DEFAULT_STIFFNESS)
    mu_def = _num(defaults, "friction", label, "defaults", DEFAULT_FRICTION)
    raw_surfaces = doc.get("surface", [])
    if not isinstance(raw_surfaces, list):
        raise SceneFileError("expected an array of tables [[surface]]", path=label, key="surface")
    surfaces = []
    for i, tab in enumerate(raw_surfaces):
        where = f"surface[{i}]"
        kind = tab.get("kind")
        if kind not in _KIND_KEYS:
            raise SceneFileError(f"expected 'plane', 'cylinder' or 'sphere', got {kind!r}",
                                 path=label, key=f"{where}.kind")
        _check_keys(tab, _COMMON_KEYS | _KIND_KEYS[kind], label, where)
        missing = sorted(_KIND_KEYS[kind] - set(tab))
        if missing:
            raise SceneFileError(f"missing (a {kind} needs {', '.join(sorted(_KIND_KEYS[kind]))})",
                                 path=label, key=f"{where}.{missing[0]}")
        name = str(tab.get("name", f"{kind}{i}"))
        try:
            if kind == "plane":
                p = origin + np.array(_num_list(tab, "point_mm", 3, label, where)) * MM
                normal = _num_list(tab, "normal", 3, label, where)
                prim: Primitive = Plane.from_point_normal(p, normal)
            elif kind == "cylinder":
                p = origin + np.array(_num_list(tab, "axis_point_mm", 3, label, where)) * MM
                prim = Cylinder(axis_point=p,
                                axis_direction=_num_list(tab, "axis_direction", 3, label, where),
                                radius=_num(tab, "radius_mm", label, where) * MM)
            else:
                c = origin + np.array(_num_list(tab, "center_mm", 3, label, where)) * MM
                prim = Sphere(center=c, radius=_num(tab, "radius_mm", label, where) * MM)
        except ValueError as err:
            raise SceneFileError(str(err), path=label, key=where) from err
        bounds = None
        if "bounds" in tab:
            bt = tab["bounds"]
            bw = f"{where}.bounds"
            if not isinstance(bt, dict):
                raise SceneFileError("expected a table", path=label, key=bw)
            _check_keys(bt, _BOUND_KEYS[kind], label, bw)
            try:
                if kind == "plane":
                    size = _num_list(bt, "size_mm", 2, label, bw)
                    bounds = RectBounds(
                        center=origin + np.array(_num_list(bt, "center_mm", 3, label, bw)) * MM,
                        u_axis=_num_list(bt, "u_axis", 3, label, bw),
                        half_size=(size[0] * MM / 2, size[1] * MM / 2))
                elif kind == "cylinder":
                    bounds = AxialBounds(
                        center=origin + np.array(_num_list(bt, "center_mm", 3, label, bw)) * MM,
                        half_length=_num(bt, "length_mm", label, bw) * MM / 2)
                else:
                    bounds = CapBounds(axis=_num_list(bt, "cap_axis", 3, label, bw),
                                       half_angle=_num(bt, "cap_half_angle_deg", label, bw) * DEG)
            except ValueError as err:
                raise SceneFileError(str(err), path=label, key=bw) from err
        try:
            surfaces.append(scene_type.surface_type(
                name=name, primitive=prim,
                stiffness=_stiffness(tab, label, where, k_def),
                friction=_num(tab, "friction", label, where, mu_def),
                bounds=bounds))
        except ValueError as err:
            raise SceneFileError(str(err), path=label, key=where) from err
    try:
        return scene_type(name=str(doc.get("name", Path(label).stem)),
                          description=str(doc.get("description", "")),
                          surfaces=tuple(surfaces), source=label)
    except ValueError as err:
        raise SceneFileError(str(err), path=label, key="surface") from err
