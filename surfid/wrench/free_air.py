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

from surfid.io.records import ProbeLog
from surfid.robot.poses import RunPoses
from surfid.wrench.hysteresis import hysteresis

BIAS_MARGIN = 0.3
"""Time [s] around each preliminary contact excluded from the free-air samples
of the bias-drift estimate (approach and release)."""

BIAS_CLEARANCE = 1.0e-3
"""Height [m] the unloaded tip ball must clear, along the outward normal, the
surface it last touched (or touches next) for a sample to count as free air."""

BIAS_LATERAL = 0.1
"""Distance [m] across the normal within which that clearance test applies."""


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
    n = t.shape[0]
    near = np.zeros(n, bool)
    idx = np.flatnonzero(state)
    if idx.size:
        # dilate the contact samples by margin in time
        starts = np.searchsorted(t, t[idx] - margin, "left")
        stops = np.searchsorted(t, t[idx] + margin, "right")
        mark = np.zeros(n + 1, int)
        np.add.at(mark, starts, 1)
        np.add.at(mark, stops, -1)
        near = np.cumsum(mark)[:-1] > 0
    return valid & ~near & ~_resting(poses, state, f, spring_constant)


def free_air_samples(robot, log: ProbeLog, cutoff: float, seg_params) -> np.ndarray:
    """:func:`free_air` of a log, its poses and filtered force computed here.

    ``cutoff`` [Hz] is the low-pass of the contact wrench; ``seg_params`` has
    ``enter_force`` and ``exit_force`` [N] (a
    :class:`surfid.contact.SegmentParams`). The pipeline does not call this:
    it has the poses and the filtered wrench already (:mod:`surfid.wrench.record`).
    """
    from surfid.wrench.filtering import lowpass_wrench
    from surfid.wrench.gravity import compensate_gravity

    valid = np.asarray(log.valid, bool)
    poses = RunPoses.from_joints(robot, log.q, valid)
    comp = compensate_gravity(robot, np.where(valid[:, None], log.q, 0.0), log.wrench)
    comp[~valid] = np.nan
    f = -lowpass_wrench(log.t, comp, cutoff=cutoff, valid=valid)[:, 2]
    return free_air(log.t, f, poses, enter_force=seg_params.enter_force,
                    exit_force=seg_params.exit_force,
                    spring_constant=robot.tool.spring_constant)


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


__all__ = ["BIAS_CLEARANCE", "BIAS_LATERAL", "BIAS_MARGIN", "free_air", "free_air_samples",
           "still_touching"]
