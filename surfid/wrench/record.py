"""The contact wrench of a run, computed once: the wrench stage's record.

:func:`run_wrench` takes a run's poses (:class:`surfid.robot.poses.RunPoses`,
forward kinematics done once) and its raw wrench, compensates gravity once
(the payload's weight from the sensor rotations), filters the compensated
normal force, finds the free-air samples on it
(:func:`surfid.wrench.free_air.free_air`), estimates the sensor-offset drift
there (:func:`surfid.wrench.bias.estimate_bias_drift`), removes it and
filters the corrected wrench (once). :class:`RunWrench` holds the result for
the contact stage and the fit's offset model. See ``docs/wrench.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._records import frozen
from surfid.errors import CalibrationError
from surfid.robot.model import RobotModel
from surfid.robot.poses import RunPoses
from surfid.wrench.bias import BiasDrift, estimate_bias_drift
from surfid.wrench.filtering import lowpass, lowpass_wrench
from surfid.wrench.free_air import free_air
from surfid.wrench.gravity import _gravity_wrench_from_g, reset_wrench

__all__ = ["RunWrench", "free_air_noise", "gravity_from_poses", "run_wrench"]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RunWrench:
    """Contact wrench of one run, in the sensor frame S.

    Attributes
    ----------
    compensated : ndarray, shape (n, 6)
        Gravity-compensated wrench with the bias drift removed [N, N·m] in S;
        NaN in invalid rows.
    filtered : ndarray, shape (n, 6)
        Zero-phase low-pass of ``compensated`` [N, N·m] in S; NaN in invalid rows.
    cutoff_hz : float
        Cut-off of the low-pass [Hz].
    bias : BiasDrift or None
        The removed sensor-offset drift (None: not removed).
    bias_error : str or None
        Why the drift could not be estimated (None: it was, or not asked).
    free_air : ndarray of bool, shape (n,), or None
        The free-air samples the drift was measured on (None: not asked).
    noise : ndarray, shape (3,), or None
        Robust per-sample noise [N] of the compensated force in free air,
        per force axis of S (None without a drift estimate).
    """

    compensated: NDArray[np.float64]
    filtered: NDArray[np.float64]
    cutoff_hz: float
    bias: BiasDrift | None = None
    bias_error: str | None = None
    free_air: NDArray[np.bool_] | None = None
    noise: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        if self.compensated.shape != self.filtered.shape:
            raise ValueError(f"filtered: expected shape {self.compensated.shape}, "
                             f"got {self.filtered.shape}")

    @property
    def normal_force(self) -> NDArray[np.float64]:
        """Filtered normal force ``-Fz`` [N], shape (n,)."""
        return -self.filtered[:, 2]

    @property
    def offset_entry(self) -> tuple[BiasDrift, NDArray[np.float64] | None] | None:
        """``(bias, noise)`` as :func:`surfid.wrench.offset_error.offset_factors` takes
        it; None without a drift estimate."""
        return None if self.bias is None else (self.bias, self.noise)


def gravity_from_poses(robot: RobotModel, poses: RunPoses) -> NDArray[np.float64]:
    """Wrench of the payload's weight on the sensor at every pose, (n, 6) [N, N·m] in S.

    As :func:`surfid.wrench.gravity.gravity_wrench`, from the sensor
    rotations of ``poses`` (no forward kinematics here).
    """
    p = robot.payload
    # R^T (0, 0, -g) is -g times the third row of R
    return _gravity_wrench_from_g(p, -p.gravity * poses.rotations[..., 2, :])


def free_air_noise(comp: ArrayLike, free: ArrayLike | None) -> NDArray[np.float64] | None:
    """Robust per-sample noise [N] of the compensated force ``comp`` (n, 6) on
    the free-air samples ``free`` (n,), per force axis; None with fewer than
    10 finite samples."""
    if free is None:
        return None
    f = np.asarray(comp)[np.asarray(free, bool), :3]
    f = f[np.isfinite(f).all(axis=1)]
    if f.shape[0] < 10:
        return None
    return 1.4826 * np.median(np.abs(f - np.median(f, axis=0)), axis=0)


def run_wrench(
    robot: RobotModel,
    log,
    poses: RunPoses,
    *,
    cutoff: float,
    enter_force: float,
    exit_force: float,
    remove_bias: bool = True,
    reset: ArrayLike | None = None,
) -> RunWrench:
    """The wrench stage of one run: gravity once, filter, free air, bias drift.

    Parameters
    ----------
    robot : RobotModel
    log : surfid.io.records.ProbeLog
        The run (``t`` [s], ``q`` [rad], ``wrench`` [N, N·m] in S zeroed at
        the reset pose, ``valid``).
    poses : RunPoses
        Its poses (:meth:`RunPoses.from_joints` of ``log.q``, ``log.valid``).
    cutoff : float
        Low-pass cut-off [Hz].
    enter_force, exit_force : float
        Hysteresis thresholds [N] of the preliminary contacts of the free-air test.
    remove_bias : bool
        Estimate and remove the sensor-offset drift.
    reset : array-like, shape (6,), optional
        :func:`surfid.wrench.gravity.reset_wrench` of the robot, if the caller
        has it (it is the same for every run).

    Returns
    -------
    RunWrench
        ``bias_error`` says why the drift was not removed (no free-air stretch).
    """
    valid = np.asarray(log.valid, bool)
    t = np.asarray(log.t, dtype=np.float64)
    w = np.asarray(log.wrench, dtype=np.float64)
    reset = reset_wrench(robot) if reset is None else np.asarray(reset, dtype=np.float64)
    weight = gravity_from_poses(robot, poses)
    comp = w + reset - weight - 0.0
    comp[~valid] = np.nan
    if not remove_bias:
        filtered = lowpass_wrench(t, comp, cutoff=cutoff, valid=valid)
        return RunWrench(compensated=frozen(comp), filtered=frozen(filtered), cutoff_hz=cutoff)
    # the free-air test needs the filtered normal force before the bias is
    # known: that channel alone (the same rows as the wrench's filter uses)
    rows = valid & np.isfinite(comp).all(axis=1)
    fz = lowpass(t, comp[:, 2], cutoff=cutoff, valid=rows)
    free = free_air(t, -fz, poses, enter_force=enter_force, exit_force=exit_force,
                    spring_constant=robot.tool.spring_constant)
    try:
        bias = estimate_bias_drift(robot, t, log.q, w, valid, free_air=free, compensated=comp)
    except CalibrationError as err:
        filtered = lowpass_wrench(t, comp, cutoff=cutoff, valid=valid)
        return RunWrench(compensated=frozen(comp), filtered=frozen(filtered), cutoff_hz=cutoff,
                         bias_error=str(err), free_air=frozen(free, bool))
    corrected = np.array(w)
    corrected[valid] = corrected[valid] - bias.offset(t[valid])
    comp = corrected + reset - weight - 0.0
    comp[~valid] = np.nan
    filtered = lowpass_wrench(t, comp, cutoff=cutoff, valid=valid)
    return RunWrench(compensated=frozen(comp), filtered=frozen(filtered), cutoff_hz=cutoff,
                     bias=bias, free_air=frozen(free, bool),
                     noise=free_air_noise(comp, free))
