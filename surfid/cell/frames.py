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
:func:`compare_to_nominal` gives each fitted surface's deviation from it
(both in :mod:`surfid.cell.nominal`, the conventions in
:mod:`surfid.cell.convention`; all importable from here).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid.cell.convention import AXES, FREE_AXES, frame_axes, rotation_vector
from surfid.cell.convention import pose_delta as _pose_delta
from surfid.cell.nominal import (
    NominalError,
    NominalSurface,
    compare_to_nominal,
    load_nominal,
    match_nominal,
)
from surfid.fit.primitives import Primitive
from surfid.transforms import quaternion_from_matrix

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
