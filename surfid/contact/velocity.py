"""Smoothed velocity of the tip-ball path (zero-phase Savitzky–Golay derivative).

Used by :func:`surfid.contact.contact_geometry` for the sliding direction
(friction) and the tool axis' turn rate. See ``docs/contact.md``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["DEFAULT_VELOCITY_CUTOFF_HZ", "MOTION_CUTOFF_HZ", "savgol_window", "tip_velocity"]

DEFAULT_VELOCITY_CUTOFF_HZ = 1.0
"""Approximate cut-off [Hz] of the zero-phase smoothing differentiator
applied to the ball-centre path (:func:`tip_velocity`). The sliding direction
of a probing path changes slowly (the thesis' 150 mm circle takes 80 s),
while the force noise that enters through the spring compression (1 N is
2.9 mm) is broadband; 1 Hz keeps the path and removes most of that noise
from the velocity."""

MOTION_CUTOFF_HZ = 4.0
"""Cut-off [Hz] of the smoothing differentiator on the tool's own motion (the
unloaded ball centre from the joints), which carries almost no noise: a sweep
that starts after a dwell, or the ball rolling while the controller turns the
tool, must not be smeared over a second around it (the friction they cause
acts along the motion of that moment)."""


def _stretch_bounds(t: NDArray[np.float64], ok: NDArray[np.bool_], max_gap: float | None):
    """``[start, stop)`` of runs of ``ok`` samples without time gaps (vectorised)."""
    n = t.shape[0]
    brk = np.zeros(n, bool)
    if n > 1:
        dt = np.diff(t)
        if max_gap is None:
            good = dt[np.isfinite(dt) & (dt > 0)]
            max_gap = 2.5 * float(np.median(good)) if good.size else math.inf
        brk[1:] = ~(dt <= max_gap)
    prev = np.concatenate([[False], ok[:-1]])
    nxt = np.concatenate([ok[1:], [False]])
    nbrk = np.concatenate([brk[1:], [True]])
    starts = np.flatnonzero(ok & (~prev | brk))
    stops = np.flatnonzero(ok & (~nxt | nbrk)) + 1
    return list(zip(starts.tolist(), stops.tolist(), strict=True)), max_gap


def savgol_window(cutoff: float, sample_rate: float, polyorder: int = 2) -> int:
    """Odd Savitzky–Golay window length [samples] with a -3 dB cut-off near ``cutoff``.

    Uses Schafer's approximation (IEEE Signal Processing Magazine, 2011) of
    the cut-off of a degree-``N`` smoother of ``2M + 1`` samples,
    ``f_c / f_nyquist ≈ (N + 1) / (3.2 M - 4.6)``.

    Examples
    --------
    >>> savgol_window(1.0, 200.0)
    191
    """
    nyq = 0.5 * sample_rate
    m = ((polyorder + 1) * nyq / cutoff + 4.6) / 3.2
    return 2 * max(round(m), 1) + 1


def tip_velocity(
    t: ArrayLike,
    centers: ArrayLike,
    *,
    cutoff: float = DEFAULT_VELOCITY_CUTOFF_HZ,
    valid: ArrayLike | None = None,
    max_gap: float | None = None,
) -> NDArray[np.float64]:
    """Smoothed velocity of a point path (zero-phase Savitzky–Golay derivative).

    Each stretch of valid samples without a time gap is differentiated with
    a quadratic Savitzky–Golay filter (:func:`scipy.signal.savgol_filter`,
    ``deriv=1``, edges by a polynomial fit) whose window gives a cut-off of
    about ``cutoff`` (:func:`savgol_window`; shorter stretches use all their
    samples). The filter is symmetric, so there is no lag, and it is exact
    for paths that are quadratic in time over a window, edges included. The
    time step of a stretch is its median step.

    Parameters
    ----------
    t : array-like, shape (n,)
        Time stamps [s], increasing.
    centers : array-like, shape (n, 3)
        Positions [m].
    cutoff : float
        Approximate cut-off [Hz] of the smoothing.
    valid : array-like of bool, shape (n,), optional
        Samples to use; others (and NaN rows) come back NaN.
    max_gap : float, optional
        Time step [s] that splits the path (default 2.5 median steps).

    Returns
    -------
    velocity : ndarray, shape (n, 3)
        [m/s]; NaN in invalid rows and in stretches of one sample.

    Examples
    --------
    >>> t = np.arange(400) * 0.005
    >>> p = np.column_stack([0.01 * t, 0.5 * t**2, np.zeros(400)])
    >>> v = tip_velocity(t, p)
    >>> bool(np.allclose(v[:, 0], 0.01) and np.allclose(v[:, 1], t))
    True
    """
    from scipy.signal import savgol_filter

    t = np.ascontiguousarray(t, dtype=np.float64)
    x = np.ascontiguousarray(centers, dtype=np.float64)
    n = t.shape[0]
    if t.ndim != 1:
        raise ValueError(f"t: expected shape (n,), got {t.shape}")
    if x.shape != (n, 3):
        raise ValueError(f"centers: expected shape ({n}, 3), got {x.shape}")
    if not (math.isfinite(cutoff) and cutoff > 0):
        raise ValueError(f"cutoff: expected a finite frequency > 0 [Hz], got {cutoff!r}")
    ok = np.isfinite(x).all(axis=1) & np.isfinite(t)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    out = np.full((n, 3), np.nan)
    bounds, _ = _stretch_bounds(t, ok, max_gap)
    for a, b in bounds:
        m = b - a
        if m < 2:
            continue
        dt = float(np.median(np.diff(t[a:b])))
        if m == 2:
            out[a:b] = (x[a + 1] - x[a]) / dt
            continue
        window = min(savgol_window(cutoff, 1.0 / dt), m if m % 2 else m - 1)
        order = min(2, window - 1)
        out[a:b] = savgol_filter(x[a:b], window, order, deriv=1, delta=dt, axis=0,
                                 mode="interp")
    return out
