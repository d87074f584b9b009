"""Free-air samples of a probing log, for the sensor-offset (bias drift) estimate.

In free air the gravity-compensated wrench is the sensor offset alone. A
sample counts as free air when it is valid, at least :data:`BIAS_MARGIN` from
any contact found by hysteresis on the filtered force, and the pen cannot
still be resting on the surface (a lift shorter than the spring compression,
:func:`still_touching`). :func:`free_air_samples` works on logs that are
mostly in contact, where the median of the whole log would be the contact
force, not the offset. See ``docs/wrench.md``.
"""

from __future__ import annotations

import numpy as np

from surfid.io.records import ProbeLog

BIAS_MARGIN = 0.3
"""Time [s] around each preliminary contact excluded from the free-air samples
of the bias-drift estimate (approach and release)."""


def free_air_samples(robot, log: ProbeLog, cutoff: float, seg_params) -> np.ndarray:
    """Free-air samples: valid and at least :data:`BIAS_MARGIN` from any contact.

    Contacts come from the hysteresis on the filtered, gravity-compensated
    force before any bias correction (the sensor was zeroed at the reset pose,
    so the remaining offset is small compared with the contact threshold).
    This matters for logs that are mostly in contact, where the median of the
    whole log would be the contact force, not the offset.
    """
    from surfid.contact.segment import hysteresis
    from surfid.wrench.filtering import lowpass_wrench
    from surfid.wrench.gravity import compensate_gravity

    valid = np.asarray(log.valid, bool)
    comp = compensate_gravity(robot, np.where(valid[:, None], log.q, 0.0), log.wrench)
    comp[~valid] = np.nan
    f = -lowpass_wrench(log.t, comp, cutoff=cutoff, valid=valid)[:, 2]
    state = hysteresis(np.where(valid, f, np.nan), seg_params.enter_force,
                       seg_params.exit_force, ok=valid)
    t = log.t
    near = np.zeros(log.n, bool)
    idx = np.flatnonzero(state)
    if idx.size:
        # dilate the contact samples by BIAS_MARGIN in time
        starts = np.searchsorted(t, t[idx] - BIAS_MARGIN, "left")
        stops = np.searchsorted(t, t[idx] + BIAS_MARGIN, "right")
        mark = np.zeros(log.n + 1, int)
        np.add.at(mark, starts, 1)
        np.add.at(mark, stops, -1)
        near = np.cumsum(mark)[:-1] > 0
    return valid & ~near & ~still_touching(robot, log, state, f)


BIAS_CLEARANCE = 1.0e-3
"""Height [m] the unloaded tip ball must clear, along the outward normal, the
surface it last touched (or touches next) for a sample to count as free air."""


BIAS_LATERAL = 0.1
"""Distance [m] across the normal within which that clearance test applies."""


def still_touching(robot, log: ProbeLog, state: np.ndarray, force: np.ndarray) -> np.ndarray:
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

    Parameters
    ----------
    state : ndarray of bool, shape (n,)
        Preliminary contacts (hysteresis).
    force : ndarray, shape (n,)
        Filtered normal force [N] (for the compression at the edges).
    """
    from surfid.contact.geometry import contact_geometry

    n = log.n
    out = np.zeros(n, bool)
    on = np.asarray(state, bool)
    valid = np.asarray(log.valid, bool)
    prev = np.concatenate([[False], on[:-1]])
    nxt = np.concatenate([on[1:], [False]])
    edges = np.flatnonzero(on & (~prev | ~nxt))  # first and last samples of contacts
    off = np.flatnonzero(~on & valid)
    if edges.size == 0 or off.size == 0:
        return out
    q = np.where(valid[:, None], log.q, 0.0)
    geo = contact_geometry(robot, log.t, q, np.zeros((n, 6)), estimator="tool",
                           compensate_spring=False)
    unloaded, normal = geo.centers_base, geo.normals_tool
    comp = np.nan_to_num(np.maximum(force[edges], 0.0)) / robot.tool.spring_constant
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


__all__ = ["BIAS_CLEARANCE", "BIAS_LATERAL", "BIAS_MARGIN", "free_air_samples", "still_touching"]
