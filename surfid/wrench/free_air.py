"""Free-air samples of a probing log, for the sensor-offset (bias drift) estimate.

In free air the gravity-compensated wrench is the sensor offset alone. A
sample counts as free air when it is valid, at least :data:`BIAS_MARGIN` from
any contact found by hysteresis on the filtered force, and the pen cannot
still be resting on the surface (a lift shorter than the spring compression,
:func:`still_touching`). :func:`free_air` is the detector, on a run's poses
(:class:`surfid.robot.poses.RunPoses`) and filtered normal force computed
once by the pipeline; :func:`free_air_samples` computes both from a log. It
works on logs that are mostly in contact, where the median of the whole log
would be the contact force, not the offset. See ``docs/wrench.md``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from surfid._validate import as_joints, as_wrench
from surfid.io.records import ProbeLog
from surfid.robot.model import Payload, RobotModel
from surfid.robot.poses import RunPoses
from surfid.wrench.filtering import lowpass
from surfid.wrench.gravity import compensate_gravity
from surfid.wrench.hysteresis import hysteresis

BIAS_MARGIN = 0.3
"""Time [s] around each preliminary contact excluded from the free-air samples
of the bias-drift estimate (approach and release)."""

BIAS_CLEARANCE = 1.0e-3
"""Height [m] the unloaded tip ball must clear, along the outward normal, the
surface it last touched (or touches next) for a sample to count as free air."""

BIAS_LATERAL = 0.1
"""Distance [m] across the normal within which that clearance test applies."""

DILATE_TOL = 1e-12
"""Time tolerance [s] of :func:`free_air_mask`'s margin (as
:func:`surfid.wrench.filtering.dilate_mask` has it)."""


def usable_samples(t, q, w, valid) -> NDArray[np.bool_]:
    """Samples with finite time, joints and wrench (and ``valid``, if given), shape (n,)."""
    ok = np.isfinite(t) & np.isfinite(q).all(1) & np.isfinite(w).all(1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    return ok


def near_contact(t: ArrayLike, state: ArrayLike, margin: float, *,
                 tol: float = 0.0) -> NDArray[np.bool_]:
    """Samples within ``margin`` [s] (plus ``tol`` [s]) of a contact sample.

    Parameters
    ----------
    t : array-like, shape (n,)
        Time stamps [s], increasing.
    state : array-like of bool, shape (n,)
        Contact samples.
    margin, tol : float
        [s].

    Returns
    -------
    ndarray of bool, shape (n,)

    Examples
    --------
    >>> near_contact([0.0, 0.1, 0.2, 0.3, 0.4], [False, False, True, False, False], 0.1,
    ...              tol=1e-12).tolist()
    [False, True, True, True, False]
    """
    t = np.asarray(t, dtype=np.float64)
    n = t.shape[0]
    idx = np.flatnonzero(np.asarray(state, bool))
    if not idx.size:
        return np.zeros(n, bool)
    starts = np.searchsorted(t, t[idx] - margin - tol, "left")
    stops = np.searchsorted(t, t[idx] + margin + tol, "right")
    mark = np.zeros(n + 1, int)
    np.add.at(mark, starts, 1)
    np.add.at(mark, stops, -1)
    return np.cumsum(mark)[:-1] > 0


def free_air(
    t: ArrayLike,
    normal_force: ArrayLike,
    poses: RunPoses,
    *,
    enter_force: float,
    exit_force: float,
    spring_constant: float,
    margin: float = BIAS_MARGIN,
) -> NDArray[np.bool_]:
    """Free-air samples: valid, at least ``margin`` from any contact, not resting.

    Parameters
    ----------
    t : array-like, shape (n,)
        Time stamps [s], increasing.
    normal_force : array-like, shape (n,)
        Filtered, gravity-compensated normal force ``-Fz`` [N] before any bias
        correction (the sensor was zeroed at the reset pose, so the remaining
        offset is small compared with the contact threshold); NaN where invalid.
    poses : RunPoses
        The run's poses (``valid``, unloaded ball centres, tool axis).
    enter_force, exit_force : float
        Hysteresis thresholds of the preliminary contacts [N].
    spring_constant : float
        Of the tool's spring [N/m] (for the compression at the contact edges).
    margin : float
        Time [s] removed around each preliminary contact.

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    t = np.asarray(t, dtype=np.float64)
    valid = poses.valid
    f = np.asarray(normal_force, dtype=np.float64)
    state = hysteresis(np.where(valid, f, np.nan), enter_force, exit_force, ok=valid)
    near = near_contact(t, state, margin)
    return valid & ~near & ~_resting(poses, state, f, spring_constant)


def free_air_samples(robot, log: ProbeLog, cutoff: float, seg_params) -> np.ndarray:
    """:func:`free_air` of a log, its poses and filtered force computed here.

    ``cutoff`` [Hz] is the low-pass of the contact wrench; ``seg_params`` has
    ``enter_force`` and ``exit_force`` [N] (a
    :class:`surfid.contact.SegmentParams`). The pipeline does not call this:
    it has the poses and the filtered wrench already (:mod:`surfid.wrench.record`).
    """
    from surfid.wrench.filtering import lowpass_wrench

    valid = np.asarray(log.valid, bool)
    poses = RunPoses.from_joints(robot, log.q, valid)
    comp = compensate_gravity(robot, np.where(valid[:, None], log.q, 0.0), log.wrench)
    comp[~valid] = np.nan
    f = -lowpass_wrench(log.t, comp, cutoff=cutoff, valid=valid)[:, 2]
    return free_air(log.t, f, poses, enter_force=seg_params.enter_force,
                    exit_force=seg_params.exit_force,
                    spring_constant=robot.tool.spring_constant)


def free_air_mask(
    robot: RobotModel,
    t: ArrayLike,
    q: ArrayLike,
    wrench_s: ArrayLike,
    valid: ArrayLike | None = None,
    *,
    payload: Payload | None = None,
    offset: ArrayLike | None = None,
    contact_force: float = 2.0,
    margin: float = 0.2,
    smooth_hz: float = 5.0,
) -> NDArray[np.bool_]:
    """Samples in free air: the filtered compensated force stays near the offset.

    The detector of :func:`surfid.wrench.bias.estimate_bias_drift` when no
    free-air samples are given (no segmentation thresholds needed): a
    deviation of the low-passed compensated force from the offset above
    ``contact_force`` is contact, and samples within ``margin`` of it
    (:func:`near_contact`) are not free air. :func:`free_air` is the
    pipeline's variant (hysteresis and the resting test).

    Parameters
    ----------
    robot : RobotModel
    t : array-like, shape (n,)
        [s].
    q : array-like, shape (n, 6)
        Joint angles [rad].
    wrench_s : array-like, shape (n, 6)
        Reset-zeroed readings in S [N, N·m].
    valid : array-like of bool, shape (n,), optional
    payload : Payload, optional
        Default ``robot.payload``.
    offset : array-like, shape (6,) or (n, 6), optional
        Current offset estimate; default the median compensated wrench.
    contact_force : float
        [N]: a filtered force deviation above this is contact.
    margin : float
        [s] removed around each contact (approach and release).
    smooth_hz : float
        Low-pass [Hz] applied before the test (zero phase).

    Returns
    -------
    ndarray of bool, shape (n,)
    """
    t = np.asarray(t, dtype=np.float64)
    q = as_joints(q)
    w = as_wrench(wrench_s, "wrench_s")
    ok = usable_samples(t, q, w, valid)
    comp = np.full_like(w, np.nan)
    comp[ok] = compensate_gravity(robot, q[ok], w[ok], payload)
    comp = lowpass(t, comp, cutoff=smooth_hz, valid=ok)
    if offset is None:
        base = np.median(comp[ok], axis=0) if np.any(ok) else np.zeros(6)
    else:
        base = as_wrench(offset, "offset")
    dev = np.full(t.shape[0], np.inf)
    dev[ok] = np.linalg.norm((comp - base)[ok, :3], axis=1)
    return ok & ~near_contact(t, ok & (dev > contact_force), margin, tol=DILATE_TOL)


def still_touching(robot, log: ProbeLog, state: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Samples off contact at which the pen may still rest on the surface
    (:func:`free_air`'s resting test on a log; its poses computed here).

    Parameters
    ----------
    state : ndarray of bool, shape (n,)
        Preliminary contacts (hysteresis).
    force : ndarray, shape (n,)
        Filtered normal force [N] (for the compression at the edges).
    """
    poses = RunPoses.from_joints(robot, log.q, log.valid)
    return _resting(poses, state, force, robot.tool.spring_constant)


def _resting(poses: RunPoses, state: np.ndarray, force: np.ndarray,
             spring_constant: float) -> np.ndarray:
    """Samples off contact at which the pen may still rest on the surface.

    A pause between contacts is free air only if the tool was lifted by more
    than the spring compression: at a contact's first or last sample ``j``
    the touching ball centre is the unloaded one ``U_j`` raised by the
    compression ``c_j`` along the outward normal ``n_j`` (the tool axis), so
    a sample ``k`` nearby (within :data:`BIAS_LATERAL` across ``n_j``) whose
    unloaded ball centre ``U_k`` has ``(U_k - U_j) . n_j < c_j +``
    :data:`BIAS_CLEARANCE` may still touch (below the exit force). Its
    "free-air" median would be the light contact force, not the sensor
    offset: raster lifts shorter than the compression (10 mm at 4 N, which is
    11.4 mm) do that, and such a stretch read as free air biased the offset
    by the contact force.
    """
    n = poses.n
    out = np.zeros(n, bool)
    on = np.asarray(state, bool)
    valid = poses.valid
    prev = np.concatenate([[False], on[:-1]])
    nxt = np.concatenate([on[1:], [False]])
    edges = np.flatnonzero(on & (~prev | ~nxt))  # first and last samples of contacts
    off = np.flatnonzero(~on & valid)
    if edges.size == 0 or off.size == 0:
        return out
    unloaded, normal = poses.tcp_unloaded, poses.tool_axis
    comp = np.nan_to_num(np.maximum(force[edges], 0.0)) / spring_constant
    pos = np.searchsorted(edges, off)
    for side in (pos - 1, pos):  # the contact edge before and after each sample
        ok = (side >= 0) & (side < edges.size)
        j, k = side[ok], off[ok]
        e = edges[j]
        d = unloaded[k] - unloaded[e]
        height = np.einsum("ij,ij->i", d, normal[e])
        lateral = np.linalg.norm(d - height[:, None] * normal[e], axis=1)
        touch = (height < comp[j] + BIAS_CLEARANCE) & (lateral < BIAS_LATERAL)
        out[k[touch]] = True
    return out


__all__ = ["BIAS_CLEARANCE", "BIAS_LATERAL", "BIAS_MARGIN", "DILATE_TOL", "free_air",
           "free_air_mask", "free_air_samples", "near_contact", "still_touching",
           "usable_samples"]
