"""Sensor-mount misalignment: a 12-unknown free-air force fit, projected onto SO(3).

:func:`fit_mount` fits ``f = A g_S + f0`` (:data:`MOUNT_PARAMETERS`) with the
observability check of :mod:`surfid.calibration.observability` and takes the
rotation nearest to ``A^T / m`` as the mount error (:class:`MountFit`). See
``docs/wrench.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._records import frozen, json_finite, json_float, json_floats
from surfid._validate import as_joints, as_wrench
from surfid.calibration.observability import (
    Resolution,
    Unobservable,
    _null_combinations,
    _observable_lstsq,
    _partners,
    _reference_mass,
    _structural_reason,
    _weak_reason,
)
from surfid.errors import CalibrationError
from surfid.robot.model import RobotModel
from surfid.wrench.gravity import gravity_in_sensor

MOUNT_PARAMETERS = (*(f"A_{r}{c}" for r in "xyz" for c in "xyz"), "f0_x", "f0_y", "f0_z")
"""Unknowns of :func:`fit_mount`: ``f = A g_S + f0``, A [kg] (row: force axis,
column: gravity axis in nominal S), f0 [N]."""


@dataclass(frozen=True, slots=True, kw_only=True)
class MountFit:
    """Small rotation of the sensor mount from a 12-unknown force fit.

    ``f = A g_S + f0`` with ``g_S`` from the nominal kinematics; if the true
    sensor frame is the nominal one rotated by ``E``, ``A = m E^T``. ``E`` is
    the rotation nearest to ``A^T / m`` (SVD projection onto SO(3)).

    Attributes
    ----------
    values, std_errors : ndarray, shape (12,)
        :data:`MOUNT_PARAMETERS`; NaN where unobservable.
    observable : ndarray of bool, shape (12,)
    rank : int
    condition_number : float
    rotation : ndarray, shape (3, 3)
        ``E``: pose of the true S in the nominal S (NaN if not determined).
    rotation_vector : ndarray, shape (3,)
        Axis times angle [rad] of ``E``, in nominal S.
    rotation_vector_std : ndarray, shape (3,)
        Its standard errors [rad] (small-angle approximation).
    angle : float
        Misalignment angle [rad].
    mass : float
        Mean singular value of A [kg].
    unobservable : tuple of Unobservable
    residual_rms : ndarray, shape (3,)
        [N].
    """

    values: NDArray[np.float64]
    std_errors: NDArray[np.float64]
    observable: NDArray[np.bool_]
    rank: int
    condition_number: float
    rotation: NDArray[np.float64]
    rotation_vector: NDArray[np.float64]
    rotation_vector_std: NDArray[np.float64]
    angle: float
    mass: float
    unobservable: tuple[Unobservable, ...]
    residual_rms: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("values", "std_errors", "rotation", "rotation_vector",
                     "rotation_vector_std", "residual_rms"):
            object.__setattr__(self, name, frozen(getattr(self, name)))
        object.__setattr__(self, "observable", frozen(self.observable, bool))

    @property
    def determined(self) -> bool:
        """All twelve unknowns are observable."""
        return bool(np.all(self.observable))

    def to_dict(self) -> dict:
        """JSON-ready dict (SI, radians)."""
        return {
            "determined": self.determined,
            "rank": self.rank,
            "condition_number": json_finite(self.condition_number),
            "angle_rad": json_float(self.angle),
            "rotation_vector_rad": json_floats(self.rotation_vector),
            "rotation_vector_std_rad": json_floats(self.rotation_vector_std),
            "rotation": [json_floats(r) for r in self.rotation],
            "mass_kg": json_float(self.mass),
            "parameters": {
                n: {"value": json_float(v), "std": json_float(s), "observable": bool(o)}
                for n, v, s, o in zip(MOUNT_PARAMETERS, self.values, self.std_errors,
                                      self.observable, strict=True)
            },
            "residual_rms_N": json_floats(self.residual_rms),
            "unobservable": [u.to_dict() for u in self.unobservable],
        }


def fit_mount(
    robot: RobotModel,
    q: ArrayLike,
    wrench_s: ArrayLike,
    *,
    gravity: float | None = None,
    resolution: Resolution | None = None,
) -> MountFit:
    """Estimate a small rotation of the sensor mount from free-air forces.

    Needs gravity directions in S that are not on one plane or cone (not only
    one joint swept): otherwise the response along the missing direction is
    unobservable and the rotation is refused (NaN, with the reason).

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (n, 6)
        Joint angles [rad] of free-air samples.
    wrench_s : array-like, shape (n, 6)
        Reset-zeroed readings in S [N, N·m] (only the forces are used).
    gravity : float, optional
        [m/s²].
    resolution : Resolution, optional
        As in :func:`fit_payload` (``mount_angle`` and ``force`` apply).

    Returns
    -------
    MountFit
    """
    from scipy.spatial.transform import Rotation

    res_cfg = resolution or Resolution()
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    n = q.shape[0]
    if n < 4:
        raise CalibrationError(f"mount fit needs at least 4 free-air samples, got {n}")
    g = robot.payload.gravity if gravity is None else float(gravity)
    g_s = gravity_in_sensor(robot, q, g)
    a = np.zeros((n, 3, 12))
    for i in range(3):
        a[:, i, 3 * i : 3 * i + 3] = g_s
        a[:, i, 9 + i] = 1.0
    m_ref = _reference_mass(robot)
    units = np.r_[[m_ref * res_cfg.mount_angle] * 9, [res_cfg.force] * 3]
    f = w[:, :3]
    first = _observable_lstsq(a.reshape(-1, 12), f.reshape(-1), units, res_cfg.rcond,
                              res_cfg.loading_tol)
    sig = np.maximum(np.sqrt(np.mean(first.residuals.reshape(n, 3) ** 2, axis=0)), 1e-3)
    sol = _observable_lstsq((a / sig[None, :, None]).reshape(-1, 12), (f / sig).reshape(-1),
                            units, res_cfg.rcond, res_cfg.loading_tol)
    std = sol.std_errors()
    observable = sol.structural & (std <= units)
    values = np.where(observable, sol.values, np.nan)
    combos = _null_combinations(sol.near_null, MOUNT_PARAMETERS)
    structural_why = _structural_reason(g_s, "mount")
    unobs = tuple(
        Unobservable(
            parameter=name, loading=float(sol.loadings[j]),
            reason=structural_why if not sol.structural[j] else _weak_reason(
                g_s, std[j], units[j], "kg" if j < 9 else "N", 1.0),
            confounded_with=_partners(name, MOUNT_PARAMETERS, combos),
            std_error=float(std[j]),
        )
        for j, name in enumerate(MOUNT_PARAMETERS) if not observable[j]
    )
    rot = np.full((3, 3), np.nan)
    rotvec = np.full(3, np.nan)
    rotvec_std = np.full(3, np.nan)
    angle = mass = math.nan
    if np.all(observable):
        mat = values[:9].reshape(3, 3)
        u, sv, vt = np.linalg.svd(mat)
        d = np.sign(np.linalg.det(u @ vt))
        et = u @ np.diag([1.0, 1.0, d]) @ vt  # nearest rotation to A / m = E^T
        rot = et.T
        mass = float(np.mean(sv))
        rotvec = Rotation.from_matrix(rot).as_rotvec()
        angle = float(np.linalg.norm(rotvec))
        # small angles: A = m (I - [theta]x), theta_x = (A_yz - A_zy) / 2m, ...
        sa = std[:9].reshape(3, 3)
        rotvec_std = np.array([math.hypot(sa[1, 2], sa[2, 1]), math.hypot(sa[2, 0], sa[0, 2]),
                               math.hypot(sa[0, 1], sa[1, 0])]) / (2 * mass)
    return MountFit(
        values=values, std_errors=std, observable=observable, rank=sol.rank,
        condition_number=sol.condition_number, rotation=rot,
        rotation_vector=rotvec, rotation_vector_std=rotvec_std, angle=angle, mass=mass,
        unobservable=unobs,
        residual_rms=np.sqrt(np.mean((sol.residuals.reshape(n, 3) * sig) ** 2, axis=0)),
    )


__all__ = ["MOUNT_PARAMETERS", "MountFit", "fit_mount"]
