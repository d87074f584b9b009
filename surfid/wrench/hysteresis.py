"""Two-threshold (hysteresis) contact state on a normal force.

Shared by the free-air test of the wrench stage
(:mod:`surfid.wrench.free_air`) and the contact segmentation
(:mod:`surfid.contact.segment`), which imports it from here: the wrench stage
comes first in the pipeline and must not import the contact stage.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["gap_breaks", "hysteresis"]


def gap_breaks(
    t: NDArray[np.float64], max_gap: float | None
) -> tuple[NDArray[np.bool_], float]:
    """``breaks[i]``: sample i starts a new stretch (i = 0 or a gap before it)."""
    n = t.shape[0]
    breaks = np.zeros(n, bool)
    if n:
        breaks[0] = True
    if n < 2:
        return breaks, math.inf if max_gap is None else max_gap
    dt = np.diff(t)
    if max_gap is None:
        good = dt[np.isfinite(dt) & (dt > 0)]
        max_gap = 2.5 * float(np.median(good)) if good.size else math.inf
    breaks[1:] = ~(dt <= max_gap)
    return breaks, max_gap


def hysteresis(
    force: ArrayLike,
    enter_force: float,
    exit_force: float,
    *,
    ok: ArrayLike | None = None,
    breaks: ArrayLike | None = None,
) -> NDArray[np.bool_]:
    """Two-threshold contact state, without a loop over samples.

    A sample with ``force >= enter_force`` is in contact, one with
    ``force <= exit_force`` or ``ok`` false is out, and any other sample
    copies the state of the last decided sample before it (forward fill of the decided indices with
    ``np.maximum.accumulate``). A sample where ``breaks`` is true and that is
    not decided starts out of contact.

    Parameters
    ----------
    force : array-like, shape (n,)
        Normal force [N].
    enter_force, exit_force : float
        Thresholds [N], ``exit_force < enter_force``.
    ok : array-like of bool, shape (n,), optional
        False forces the state out (invalid samples). NaN forces are not ok.
    breaks : array-like of bool, shape (n,), optional
        True where the history is lost (start of the log, after a gap).

    Returns
    -------
    state : ndarray of bool, shape (n,)

    Examples
    --------
    >>> hysteresis([0, 2.5, 1.5, 1.5, 0.5, 1.5, 3.0], 2.0, 1.0).tolist()
    [False, True, True, True, False, False, True]
    """
    f = np.asarray(force, dtype=np.float64)
    n = f.shape[0]
    good = np.isfinite(f) if ok is None else np.asarray(ok, bool) & np.isfinite(f)
    mark = np.full(n, -1, np.int8)
    with np.errstate(invalid="ignore"):
        mark[f <= exit_force] = 0
        mark[f >= enter_force] = 1
    mark[~good] = 0
    brk = np.zeros(n, bool) if breaks is None else np.asarray(breaks, bool)
    if n:
        brk = brk.copy()
        brk[0] = True
    mark[brk & (mark < 0)] = 0
    idx = np.where(mark >= 0, np.arange(n), 0)
    np.maximum.accumulate(idx, out=idx)
    return mark[idx] == 1
