"""The thesis' payload method (section 3.4, eqs. 5-6), computed side by side.

:func:`thesis_payload` applies the thesis' per-pose equations for the mass and
its torque-over-force lever along z_S to one reading per pose (the thesis swept
q5); :func:`surfid.calibration.calibrate_payload` reports the result
(:class:`ThesisPayloadEstimate`) next to the least-squares fit of
:mod:`surfid.calibration.payload`. See ``docs/wrench.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._records import frozen, json_float, json_floats
from surfid._validate import as_joints, as_wrench
from surfid.robot.model import RobotModel
from surfid.wrench.gravity import gravity_in_sensor


@dataclass(frozen=True, slots=True, kw_only=True)
class ThesisPayloadEstimate:
    """The thesis' mass and lever from per-pose readings (section 3.4).

    ``alpha`` is the elevation of gravity above the xy plane of S
    (``sin alpha = g_S,z / g``); on the thesis' q5 sweep it equals q5. Per pose
    eq. 5 gives ``m = sqrt(fx² + fy²) / (g cos alpha)`` (used where
    ``cos alpha > 0.3``), eq. 6 gives ``m = fz / (g (sin alpha - 1))`` (the
    reset added back; used where ``1 - sin alpha > 0.3``); the mass is the
    mean of all of them, as in the thesis. The lever along z_S is
    ``(my fx - mx fy) / (fx² + fy²)`` (torque divided by force, both ratios
    combined), averaged over poses with a lateral force above 0.3 m g.

    Attributes
    ----------
    mass, mass_eq5, mass_eq6, mass_std : float
        [kg]; ``mass_std`` is the standard error of the mean.
    lever, lever_std : float
        [m].
    n_poses : int
    alpha : ndarray, shape (k,)
        [rad] per pose.
    mass_per_pose_eq5, mass_per_pose_eq6, lever_per_pose : ndarray, shape (k,)
        NaN where the equation was not used.
    """

    mass: float
    mass_eq5: float
    mass_eq6: float
    mass_std: float
    lever: float
    lever_std: float
    n_poses: int
    alpha: NDArray[np.float64]
    mass_per_pose_eq5: NDArray[np.float64]
    mass_per_pose_eq6: NDArray[np.float64]
    lever_per_pose: NDArray[np.float64]

    def __post_init__(self) -> None:
        for name in ("alpha", "mass_per_pose_eq5", "mass_per_pose_eq6", "lever_per_pose"):
            object.__setattr__(self, name, frozen(getattr(self, name)))

    def to_dict(self) -> dict:
        """JSON-ready dict (SI)."""
        return {
            "mass_kg": json_float(self.mass),
            "mass_eq5_kg": json_float(self.mass_eq5),
            "mass_eq6_kg": json_float(self.mass_eq6),
            "mass_std_kg": json_float(self.mass_std),
            "lever_m": json_float(self.lever),
            "lever_std_m": json_float(self.lever_std),
            "n_poses": self.n_poses,
            "alpha_rad": json_floats(self.alpha),
        }


def _mean_sem(x: NDArray[np.float64]) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan
    sem = float(np.std(x, ddof=1) / math.sqrt(x.size)) if x.size > 1 else math.nan
    return float(np.mean(x)), sem


def thesis_payload(
    robot: RobotModel, q: ArrayLike, wrench_s: ArrayLike, gravity: float | None = None
) -> ThesisPayloadEstimate:
    """The thesis' eqs. 5-6 and torque/force lever, on one reading per pose.

    Parameters
    ----------
    robot : RobotModel
    q : array-like, shape (k, 6)
        Joint angles [rad] of the poses.
    wrench_s : array-like, shape (k, 6)
        Reset-zeroed readings in S [N, N·m] (e.g. per-pose medians).
    gravity : float, optional
        [m/s²]; default ``robot.payload.gravity``.

    Returns
    -------
    ThesisPayloadEstimate

    References
    ----------
    Thesis, section 3.4, equations 5 and 6.
    """
    q = np.atleast_2d(as_joints(q))
    w = np.atleast_2d(as_wrench(wrench_s, "wrench_s"))
    g = robot.payload.gravity if gravity is None else float(gravity)
    g_s = gravity_in_sensor(robot, q, g)
    sin_a = np.clip(g_s[:, 2] / g, -1.0, 1.0)
    alpha = np.arcsin(sin_a)
    cos_a = np.cos(alpha)
    lateral = np.hypot(w[:, 0], w[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        m5 = np.where(cos_a > 0.3, lateral / (g * cos_a), np.nan)
        m6 = np.where(1 - sin_a > 0.3, w[:, 2] / (g * (sin_a - 1)), np.nan)
    both = np.concatenate([m5, m6])
    mass, mass_std = _mean_sem(both)
    ok = lateral > 0.3 * (mass if math.isfinite(mass) else np.inf) * g
    with np.errstate(divide="ignore", invalid="ignore"):
        lever = np.where(ok, (w[:, 4] * w[:, 0] - w[:, 3] * w[:, 1]) / lateral**2, np.nan)
    lev, lev_std = _mean_sem(lever)
    return ThesisPayloadEstimate(
        mass=mass, mass_eq5=_mean_sem(m5)[0], mass_eq6=_mean_sem(m6)[0], mass_std=mass_std,
        lever=lev, lever_std=lev_std, n_poses=int(q.shape[0]), alpha=alpha,
        mass_per_pose_eq5=m5, mass_per_pose_eq6=m6, lever_per_pose=lever,
    )


__all__ = ["ThesisPayloadEstimate", "thesis_payload"]
