"""Simulated work-cell scenes: bounded planes, cylinders and spheres with contact data.

A :class:`Scene` is a tuple of :class:`SceneSurface`, each wrapping one of the
shared primitives of :mod:`surfid.fit.primitives` (the same classes the fitter
returns) with what the simulator needs besides the shape: the contact
stiffness [N/m], the Coulomb friction coefficient and optional bounds (a
rectangle on a plane, an axial length on a cylinder, a cap on a sphere).
Scenes are read from TOML files (format in ``docs/simulator.md``, reader in
:mod:`surfid.cell.scene_file`, which the nominal placements of the work cell
share); the thesis scenes ``plane``, ``cylinder``, ``sphere`` and ``multi``
are bundled in ``surfid/sim/data``. Everything is in SI inside; the files use
``_mm`` and ``_deg`` keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from os import PathLike
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.cell.scene_file import (
    DEFAULT_FRICTION,
    DEFAULT_STIFFNESS,
    THESIS_START_DEG,
    AxialBounds,
    Bounds,
    CapBounds,
    PlacedSurface,
    RectBounds,
    SceneFileError,
    SceneLayout,
    bundled_scenes,
    layout_from_toml,
    load_layout,
    start_tcp_position,
)
from surfid.fit.primitives import Cylinder, Plane

__all__ = [
    "DEFAULT_FRICTION",
    "DEFAULT_STIFFNESS",
    "THESIS_START_DEG",
    "AxialBounds",
    "Bounds",
    "CapBounds",
    "RectBounds",
    "Scene",
    "SceneFileError",
    "SceneSurface",
    "bundled_scenes",
    "load_scene",
    "scene_from_toml",
    "start_tcp_position",
]


@dataclass(frozen=True, slots=True, kw_only=True)
class SceneSurface(PlacedSurface):
    """One surface of a scene: a primitive plus contact properties and bounds.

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

    Examples
    --------
    >>> from surfid.fit.primitives import Plane
    >>> s = SceneSurface(name="wall", primitive=Plane(normal=[0, -1, 0], offset=-0.5))
    >>> p, n, d = s.closest([[0.1, 0.2, 0.3]])
    >>> p.round(6).tolist(), n.tolist(), d.round(6).tolist()
    ([[0.1, 0.5, 0.3]], [[0.0, -1.0, 0.0]], [0.3])
    """

    def closest(self, points: ArrayLike):
        """Closest points of the bounded surface, with normals and distances.

        Where the projection onto the primitive lies inside the bounds this
        is the projection, the outward normal and the signed distance
        (negative in the material). Beyond the bounds, for points outside the
        primitive, it is the nearest point of the boundary, the unit vector
        from there to the point and the (positive) Euclidean distance, so a
        ball rolls over an edge; points beyond the bounds on the material
        side get distance +inf (the surface does not exist there; a
        neighbouring surface of the same body covers them).

        Parameters
        ----------
        points : array-like, shape (n, 3)
            [m].

        Returns
        -------
        closest : ndarray, shape (n, 3)
            [m].
        normals : ndarray, shape (n, 3)
            Unit vectors.
        distance : ndarray, shape (n,)
            [m].
        """
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        prim, b = self.primitive, self.bounds
        if isinstance(prim, Plane):
            sd = p @ prim.normal - prim.offset
            proj = p - sd[:, None] * prim.normal
            normal = np.broadcast_to(prim.normal, p.shape).copy()
            if b is None:
                return proj, normal, sd
            u = b.u_axis
            v = np.cross(prim.normal, u)
            a = (proj - b.center) @ u
            bb = (proj - b.center) @ v
            ac = np.clip(a, -b.half_size[0], b.half_size[0])
            bc = np.clip(bb, -b.half_size[1], b.half_size[1])
            inside = (ac == a) & (bc == bb)
            edge = b.center + ac[:, None] * u + bc[:, None] * v
        elif isinstance(prim, Cylinder):
            d = prim.axis_direction
            ref = prim.axis_point if b is None else b.center
            s = (p - ref) @ d
            w = p - ref - s[:, None] * d
            rho = np.linalg.norm(w, axis=1)
            e = w / np.where(rho > 0, rho, 1.0)[:, None]
            proj = ref + s[:, None] * d + prim.radius * e
            normal = e
            sd = rho - prim.radius
            if b is None:
                return proj, normal, sd
            sc = np.clip(s, -b.half_length, b.half_length)
            inside = sc == s
            edge = ref + sc[:, None] * d + prim.radius * e
        else:
            w = p - prim.center
            rho = np.linalg.norm(w, axis=1)
            e = w / np.where(rho > 0, rho, 1.0)[:, None]
            proj = prim.center + prim.radius * e
            normal = e
            sd = rho - prim.radius
            if b is None:
                return proj, normal, sd
            ax = b.axis
            cosang = e @ ax
            inside = cosang >= math.cos(b.half_angle)
            t = e - cosang[:, None] * ax
            tn = np.linalg.norm(t, axis=1)
            t = t / np.where(tn > 0, tn, 1.0)[:, None]
            rim = math.cos(b.half_angle) * ax + math.sin(b.half_angle) * t
            edge = prim.center + prim.radius * rim
        dv = p - edge
        dist = np.linalg.norm(dv, axis=1)
        n_edge = dv / np.where(dist > 0, dist, 1.0)[:, None]
        n_edge = np.where((dist > 0)[:, None], n_edge, normal)
        out_p = np.where(inside[:, None], proj, edge)
        out_n = np.where(inside[:, None], normal, n_edge)
        out_d = np.where(inside, sd, np.where(sd > 0, dist, np.inf))
        return out_p, out_n, out_d


@dataclass(frozen=True, slots=True, kw_only=True)
class Scene(SceneLayout):
    """The surfaces the probe can touch, in the base frame [m].

    Attributes
    ----------
    name : str
    surfaces : tuple of SceneSurface
        May be empty (free air, e.g. a payload sweep).
    description : str
    source : str
        File or bundled name it was read from.
    """

    surface_type: ClassVar[type[PlacedSurface]] = SceneSurface

    def signed_distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance [m] from each point to the nearest bounded surface, shape (n,).

        Negative inside the material of an (in-bounds) surface; +inf for an
        empty scene.
        """
        p = np.atleast_2d(np.asarray(points, dtype=np.float64))
        out = np.full(p.shape[0], np.inf)
        for s in self.surfaces:
            out = np.minimum(out, s.closest(p)[2])
        return out


def load_scene(source: str | PathLike[str], robot=None) -> Scene:
    """Read a scene, a bundled name (``"plane"``, ...) or a TOML file, as a :class:`Scene`.

    Parameters, defaults and errors as :func:`surfid.cell.scene_file.load_layout`
    (which reads the same files for nominal placements); the result also
    answers distance queries.

    Examples
    --------
    The start TCP is 141.4 mm from the thesis plane (simplan.m):

    >>> scene = load_scene("plane")
    >>> round(float(scene.signed_distance([[0.85, 0.33, 1.585]])[0]) * 1000, 3)
    141.421
    """
    return load_layout(source, robot, scene_type=Scene)


def scene_from_toml(text: str, label: str = "<string>", robot=None) -> Scene:
    """Parse a scene TOML text (see :func:`load_scene`)."""
    return layout_from_toml(text, label, robot, scene_type=Scene)
