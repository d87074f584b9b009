"""Geometric primitives: plane, cylinder and sphere.

One module shared by the fitter (:mod:`surfid.fit`), the simulator's scenes and
the mesh writer. Each primitive is a frozen dataclass in SI units [m] with

- ``signed_distance(points)``: orthogonal distance, positive outside the
  material (on the side the normal points to);
- ``normal_at(points)``: unit outward normal of the closest surface point;
- ``project(points)``: the closest surface point;
- ``intersect_ray(origins, directions)``: distance to the first hit;
- ``frame(points=None)``: an object frame (4, 4), documented per class;
- ``mesh(points)``: a :class:`trimesh.Trimesh` bounded to the probed extent;
- ``to_dict()`` / ``from_dict()``: JSON-ready SI values.

The material is inside the cylinder and the sphere (solid objects) and on the
side opposite to the plane's normal. Unit normals point out of the material,
towards the tool. Conventions are in ``docs/fitting.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.fit.primitive_math import (
    _angle_range,
    _first_root,
    _frame_matrix,
    _grid_faces,
    _perpendicular,
    _points,
    _positive,
    _safe_normalize,
    _trimesh,
    _unit,
    _unit_directions,
    _vec3,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    import trimesh

__all__ = [
    "KINDS",
    "Cylinder",
    "Kind",
    "Plane",
    "Primitive",
    "Sphere",
    "primitive_from_dict",
]

Kind = Literal["plane", "cylinder", "sphere"]
KINDS: tuple[Kind, ...] = ("plane", "cylinder", "sphere")
"""Names of the primitive kinds, in order of increasing parameter count."""


# --------------------------------------------------------------------------
# small helpers (internal; inputs trusted)


# --------------------------------------------------------------------------
# primitives


@dataclass(frozen=True, slots=True, kw_only=True)
class Plane:
    """Plane ``normal · x = offset``; the material is on the side ``-normal``.

    Parameters
    ----------
    normal : array-like, shape (3,)
        Outward normal; normalised on construction (a zero vector is rejected).
    offset : float
        Signed distance of the plane from the world origin along ``normal`` [m].

    Examples
    --------
    >>> plane = Plane(normal=[0, 0, 2], offset=0.1)
    >>> plane.normal.tolist(), plane.offset
    ([0.0, 0.0, 1.0], 0.1)
    >>> plane.signed_distance([[0.0, 0.0, 0.3]]).round(6).tolist()
    [0.2]
    """

    normal: NDArray[np.float64]
    offset: float
    kind: ClassVar[Kind] = "plane"
    n_params: ClassVar[int] = 3

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _unit(self.normal, "normal"))
        off = float(self.offset)
        if not math.isfinite(off):
            raise ValueError(f"offset: expected a finite value, got {self.offset!r}")
        object.__setattr__(self, "offset", off)

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return bool(
            np.array_equal(self.normal, other.normal) and self.offset == other.offset
        )

    def __hash__(self) -> int:
        return hash((self.kind, self.normal.tobytes(), self.offset))

    @classmethod
    def from_point_normal(cls, point: ArrayLike, normal: ArrayLike) -> Plane:
        """Plane through ``point`` [m] with outward ``normal`` (normalised)."""
        n = _unit(normal, "normal")
        return cls(normal=n, offset=float(n @ _vec3(point, "point")))

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed orthogonal distance [m], shape (n,); positive on the normal side."""
        p = _points(points)
        n = self.normal
        return p[:, 0] * n[0] + p[:, 1] * n[1] + p[:, 2] * n[2] - self.offset

    def normal_at(self, points: ArrayLike) -> NDArray[np.float64]:
        """Unit outward normal, shape (n, 3) (the same everywhere)."""
        p = _points(points)
        return np.broadcast_to(self.normal, p.shape).copy()

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """Closest points on the plane [m], shape (n, 3)."""
        p = _points(points)
        return p - self.signed_distance(p)[:, None] * self.normal

    def intersect_ray(
        self, origins: ArrayLike, directions: ArrayLike
    ) -> NDArray[np.float64]:
        """Distance [m] along each ray to the plane, shape (n,); NaN if no hit.

        Directions are normalised; rays parallel to the plane or pointing away
        from it give NaN.
        """
        o = _points(origins, "origins")
        d = _unit_directions(directions)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = -self.signed_distance(o) / (d @ self.normal)
        return np.where(np.isfinite(t) & (t >= 0.0), t, np.nan)

    def frame(self, points: ArrayLike | None = None) -> NDArray[np.float64]:
        """Object frame (4, 4): z = normal, origin = projection of a point.

        The origin is the projection of the centroid of ``points`` (shape (n, 3)
        or (3,)) or, if None, of the world origin. The x axis is the world axis
        least aligned with the normal, made perpendicular to it.
        """
        ref = np.zeros(3) if points is None else _points(points).mean(axis=0)
        origin = ref - (self.normal @ ref - self.offset) * self.normal
        return _frame_matrix(origin, _perpendicular(self.normal), self.normal)

    def mesh(self, points: ArrayLike) -> trimesh.Trimesh:
        """Planar patch over the convex hull of the projected ``points``.

        Parameters
        ----------
        points : array-like, shape (n, 3)
            Probed points [m]; at least 3 not on one line.

        Returns
        -------
        mesh : trimesh.Trimesh
            Fan-triangulated convex polygon, faces oriented along ``normal``.
        """
        from scipy.spatial import ConvexHull

        p = _points(points)
        f = self.frame(p)
        uv = (p - f[:3, 3]) @ f[:3, :2]
        hull = ConvexHull(uv)
        ring = uv[hull.vertices]  # counter-clockwise
        centre = ring.mean(axis=0)
        uv_all = np.vstack([centre, ring])
        verts = f[:3, 3] + uv_all @ f[:3, :2].T
        m = ring.shape[0]
        idx = np.arange(1, m + 1)
        faces = np.stack([np.zeros(m, dtype=np.int64), idx, np.roll(idx, -1)], axis=1)
        return _trimesh(verts, faces)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: ``{"kind", "normal", "offset"}`` in SI."""
        return {
            "kind": self.kind,
            "normal": self.normal.tolist(),
            "offset": self.offset,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Plane:
        """Inverse of :meth:`to_dict`."""
        return cls(normal=data["normal"], offset=data["offset"])


@dataclass(frozen=True, slots=True, kw_only=True)
class Cylinder:
    """Infinite solid circular cylinder (material inside).

    On construction the direction is normalised and its sign fixed (the
    component of largest magnitude is positive) and ``axis_point`` becomes the
    point of the axis closest to the world origin, so equal cylinders compare
    equal.

    Parameters
    ----------
    axis_point : array-like, shape (3,)
        Any point on the axis [m].
    axis_direction : array-like, shape (3,)
        Axis direction (normalised; the sign is canonicalised).
    radius : float
        Radius [m], > 0.

    Examples
    --------
    >>> cyl = Cylinder(axis_point=[0, 5, 0], axis_direction=[0, -2, 0], radius=0.4)
    >>> cyl.axis_point.tolist(), cyl.axis_direction.tolist()
    ([0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    >>> cyl.signed_distance([[0.5, 1.0, 0.0]]).round(6).tolist()
    [0.1]
    """

    axis_point: NDArray[np.float64]
    axis_direction: NDArray[np.float64]
    radius: float
    kind: ClassVar[Kind] = "cylinder"
    n_params: ClassVar[int] = 5

    def __post_init__(self) -> None:
        a = np.array(_unit(self.axis_direction, "axis_direction"))
        if a[int(np.argmax(np.abs(a)))] < 0.0:
            a = 0.0 - a  # "0.0 -" avoids negative zeros
        p = np.array(_vec3(self.axis_point, "axis_point"))
        along = float(p @ a)
        if abs(along) > 1e-14 * max(float(np.linalg.norm(p)), 1e-300):  # idempotent
            p = p - along * a + 0.0
        a.setflags(write=False)
        p.setflags(write=False)
        object.__setattr__(self, "axis_direction", a)
        object.__setattr__(self, "axis_point", p)
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return bool(
            np.array_equal(self.axis_point, other.axis_point)
            and np.array_equal(self.axis_direction, other.axis_direction)
            and self.radius == other.radius
        )

    def __hash__(self) -> int:
        return hash(
            (
                self.kind,
                self.axis_point.tobytes(),
                self.axis_direction.tobytes(),
                self.radius,
            )
        )

    def _radial(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        w = p - self.axis_point
        return w - (w @ self.axis_direction)[:, None] * self.axis_direction

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed orthogonal distance [m], shape (n,); positive outside."""
        return np.linalg.norm(self._radial(_points(points)), axis=1) - self.radius

    def normal_at(self, points: ArrayLike) -> NDArray[np.float64]:
        """Unit outward (radial) normal, shape (n, 3); NaN for points on the axis."""
        return _safe_normalize(self._radial(_points(points)))

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """Closest points on the cylinder [m], shape (n, 3); NaN on the axis."""
        p = _points(points)
        return p - self.signed_distance(p)[:, None] * self.normal_at(p)

    def intersect_ray(
        self, origins: ArrayLike, directions: ArrayLike
    ) -> NDArray[np.float64]:
        """Distance [m] along each ray to the first hit, shape (n,); NaN if none.

        A ray starting inside the cylinder hits it on the way out.
        """
        o = self._radial(_points(origins, "origins"))
        d = _unit_directions(directions)
        dp = d - (d @ self.axis_direction)[:, None] * self.axis_direction
        a = np.einsum("ij,ij->i", dp, dp)
        b = np.einsum("ij,ij->i", o, dp)
        c = np.einsum("ij,ij->i", o, o) - self.radius**2
        return _first_root(a, b, c)

    def frame(self, points: ArrayLike | None = None) -> NDArray[np.float64]:
        """Object frame (4, 4): z = axis direction, origin on the axis.

        With ``points`` (shape (n, 3) or (3,)) the origin is the axis point at
        the centroid's axial position and x points from the axis towards the
        centroid (unless the centroid lies on the axis). Without points the
        origin is ``axis_point`` and x is the world axis least aligned with
        the axis, made perpendicular to it.
        """
        a = self.axis_direction
        if points is None:
            return _frame_matrix(self.axis_point, _perpendicular(a), a)
        c = _points(points).mean(axis=0)
        t = (c - self.axis_point) @ a
        origin = self.axis_point + t * a
        radial = c - origin
        norm = float(np.linalg.norm(radial))
        x = radial / norm if norm > 1e-9 * self.radius else _perpendicular(a)
        return _frame_matrix(origin, x, a)

    def mesh(self, points: ArrayLike, *, segments: int = 64) -> trimesh.Trimesh:
        """Cylinder segment over the probed angle range and axial length.

        Parameters
        ----------
        points : array-like, shape (n, 3)
            Probed points [m].
        segments : int, optional
            Number of facets over the angular range (at least 3).

        Returns
        -------
        mesh : trimesh.Trimesh
            Open surface (no caps), faces oriented outwards.
        """
        p = _points(points)
        f = self.frame()
        local = (p - f[:3, 3]) @ f[:3, :3]
        start, width = _angle_range(np.arctan2(local[:, 1], local[:, 0]))
        full = width > 2.0 * np.pi * (1.0 - 1.0 / max(segments, 3))
        if full:
            start, width = 0.0, 2.0 * np.pi
        z0, z1 = float(local[:, 2].min()), float(local[:, 2].max())
        k = max(int(segments), 3) + 1
        ang = start + np.linspace(0.0, width, k)
        ring = np.stack([np.cos(ang), np.sin(ang)], axis=1) * self.radius
        # vertex grid: rows = angles, columns = (z0, z1); row-major
        grid = np.empty((k, 2, 3))
        grid[:, :, :2] = ring[:, None, :]
        grid[:, 0, 2], grid[:, 1, 2] = z0, z1
        faces = _grid_faces(k, 2)  # (angle, z) order gives outward normals
        if full:  # weld the seam: the last row duplicates the first
            faces = np.where(faces >= (k - 1) * 2, faces - (k - 1) * 2, faces)
        verts = f[:3, 3] + grid.reshape(-1, 3) @ f[:3, :3].T
        return _trimesh(verts, faces)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description in SI."""
        return {
            "kind": self.kind,
            "axis_point": self.axis_point.tolist(),
            "axis_direction": self.axis_direction.tolist(),
            "radius": self.radius,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Cylinder:
        """Inverse of :meth:`to_dict`."""
        return cls(
            axis_point=data["axis_point"],
            axis_direction=data["axis_direction"],
            radius=data["radius"],
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class Sphere:
    """Solid sphere (material inside).

    Parameters
    ----------
    center : array-like, shape (3,)
        Centre [m].
    radius : float
        Radius [m], > 0.

    Examples
    --------
    >>> ball = Sphere(center=[0, 0, 0], radius=0.1)
    >>> ball.signed_distance([[0.3, 0.0, 0.0]]).round(6).tolist()
    [0.2]
    >>> ball.intersect_ray([[0.0, 0.0, 1.0]], [[0.0, 0.0, -1.0]]).round(6).tolist()
    [0.9]
    """

    center: NDArray[np.float64]
    radius: float
    kind: ClassVar[Kind] = "sphere"
    n_params: ClassVar[int] = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vec3(self.center, "center"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return bool(
            np.array_equal(self.center, other.center) and self.radius == other.radius
        )

    def __hash__(self) -> int:
        return hash((self.kind, self.center.tobytes(), self.radius))

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Signed orthogonal distance [m], shape (n,); positive outside."""
        return np.linalg.norm(_points(points) - self.center, axis=1) - self.radius

    def normal_at(self, points: ArrayLike) -> NDArray[np.float64]:
        """Unit outward (radial) normal, shape (n, 3); NaN at the centre."""
        return _safe_normalize(_points(points) - self.center)

    def project(self, points: ArrayLike) -> NDArray[np.float64]:
        """Closest points on the sphere [m], shape (n, 3); NaN at the centre."""
        return self.center + self.radius * self.normal_at(points)

    def intersect_ray(
        self, origins: ArrayLike, directions: ArrayLike
    ) -> NDArray[np.float64]:
        """Distance [m] along each ray to the first hit, shape (n,); NaN if none."""
        o = _points(origins, "origins") - self.center
        d = _unit_directions(directions)
        b = np.einsum("ij,ij->i", o, d)
        c = np.einsum("ij,ij->i", o, o) - self.radius**2
        return _first_root(np.ones_like(b), b, c)

    def frame(self, points: ArrayLike | None = None) -> NDArray[np.float64]:
        """Object frame (4, 4): origin at the centre.

        With ``points`` (shape (n, 3) or (3,)) z points from the centre towards
        their centroid (the cap axis); otherwise z is the world z. x is the
        world axis least aligned with z, made perpendicular to it.
        """
        z = np.array([0.0, 0.0, 1.0])
        if points is not None:
            v = _points(points).mean(axis=0) - self.center
            norm = float(np.linalg.norm(v))
            if norm > 1e-9 * self.radius:
                z = v / norm
        return _frame_matrix(self.center, _perpendicular(z), z)

    def mesh(self, points: ArrayLike, *, segments: int = 64) -> trimesh.Trimesh:
        """Spherical cap around the points' mean direction covering all of them.

        Parameters
        ----------
        points : array-like, shape (n, 3)
            Probed points [m].
        segments : int, optional
            Number of facets around the cap (at least 3); rings scale with it.

        Returns
        -------
        mesh : trimesh.Trimesh
            Open cap (a closed sphere if the points cover it), faces outwards.
        """
        p = _points(points)
        f = self.frame(p)
        u = _safe_normalize(p - self.center) @ f[:3, :3]
        polar = float(np.arccos(np.clip(u[:, 2].min(), -1.0, 1.0)))
        k = max(int(segments), 3)
        rings = max(2, math.ceil(k * polar / (2.0 * np.pi)) + 1)
        theta = np.linspace(0.0, polar, rings)[1:]
        phi = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
        st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
        grid = np.stack(
            [st * np.cos(phi), st * np.sin(phi), np.broadcast_to(ct, (rings - 1, k))],
            axis=-1,
        ).reshape(-1, 3)
        verts_local = np.vstack([[0.0, 0.0, 1.0], grid])
        j = np.arange(k)
        faces = [
            np.stack([np.zeros(k, dtype=np.int64), 1 + j, 1 + (j + 1) % k], axis=1)
        ]
        for r in range(rings - 2):
            a0 = 1 + r * k + j
            a1 = 1 + r * k + (j + 1) % k
            b0, b1 = a0 + k, a1 + k
            faces.append(np.stack([a0, b0, b1], axis=1))
            faces.append(np.stack([a0, b1, a1], axis=1))
        verts = self.center + self.radius * (verts_local @ f[:3, :3].T)
        return _trimesh(verts, np.concatenate(faces))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description in SI."""
        return {
            "kind": self.kind,
            "center": self.center.tolist(),
            "radius": self.radius,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Sphere:
        """Inverse of :meth:`to_dict`."""
        return cls(center=data["center"], radius=data["radius"])


Primitive = Plane | Cylinder | Sphere
"""Any of the surface primitives."""

_BY_KIND: dict[str, type[Plane] | type[Cylinder] | type[Sphere]] = {
    "plane": Plane,
    "cylinder": Cylinder,
    "sphere": Sphere,
}


def primitive_from_dict(data: Mapping[str, Any]) -> Primitive:
    """Build a primitive from :meth:`to_dict` output, dispatching on ``"kind"``.

    Raises
    ------
    ValueError
        If ``data["kind"]`` is missing or not one of :data:`KINDS`.

    Examples
    --------
    >>> primitive_from_dict({"kind": "sphere", "center": [0, 0, 0], "radius": 0.05})
    Sphere(center=array([0., 0., 0.]), radius=0.05)
    """
    kind = data.get("kind")
    if kind not in _BY_KIND:
        raise ValueError(f"kind: expected one of {list(KINDS)}, got {kind!r}")
    return _BY_KIND[kind].from_dict(data)
