"""Offline zero-phase low-pass filtering of sampled signals (wrenches, joints).

The filter is a Butterworth low-pass run forwards and backwards
(:func:`scipy.signal.sosfiltfilt`), so it has **no phase lag**: a filtered
step still crosses its half-height at the step time, and contact onsets found
on filtered forces are not delayed. The magnitude response is the square of
the Butterworth one (attenuation doubled in dB, -6 dB at the cut-off).

Invalid samples and time gaps split a signal into stretches that are filtered
separately; NaN never enters the filter and invalid rows come back as NaN.
See ``docs/wrench.md`` for the choice of the default cut-off.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

DEFAULT_CUTOFF_HZ = 5.0
"""Default cut-off [Hz] for wrenches.

Justification (``docs/wrench.md``): the thesis' force loop (PI with
Ti = 0.5 s acting through joints with time constants 0.07-0.11 s) and the
spring-mounted pen make the contact force vary below about 2 Hz, where a
5 Hz zero-phase Butterworth changes the amplitude by less than 0.1 %. The
log is sampled at 200 Hz (5 ms controller period, Nyquist 100 Hz) and the JR3
noise is broadband, so 5 Hz keeps about 1/20 of the noise power (the noise
standard deviation drops to roughly a quarter).
"""

DEFAULT_ORDER = 4
"""Default Butterworth order (applied twice by the forward-backward pass)."""


def stretches(
    t: ArrayLike, valid: ArrayLike | None = None, max_gap: float | None = None
) -> list[tuple[int, int]]:
    """Index ranges ``[start, stop)`` of contiguous valid samples without gaps.

    Parameters
    ----------
    t : array-like, shape (n,)
        Time stamps [s], increasing.
    valid : array-like of bool, shape (n,), optional
        False for samples to leave out (NaN, flagged by a reader). Default:
        all samples are valid.
    max_gap : float, optional
        A time step larger than this [s] starts a new stretch. Default: 2.5
        times the median time step.

    Returns
    -------
    list of (int, int)

    Examples
    --------
    >>> stretches([0.0, 0.1, 0.2, 0.3, 1.0, 1.1], [True, True, False, True, True, True])
    [(0, 2), (3, 4), (4, 6)]
    """
    t = np.asarray(t, dtype=np.float64)
    n = t.shape[0]
    ok = np.ones(n, bool) if valid is None else np.asarray(valid, bool).copy()
    if ok.shape != (n,):
        raise ValueError(f"valid: expected shape ({n},), got {ok.shape}")
    ok &= np.isfinite(t)
    if n == 0:
        return []
    breaks = np.zeros(n, bool)  # True where a new stretch starts before sample i
    if n > 1:
        dt = np.diff(t)
        if max_gap is None:
            good = dt[np.isfinite(dt) & (dt > 0)]
            max_gap = 2.5 * float(np.median(good)) if good.size else np.inf
        breaks[1:] = ~(dt <= max_gap)
    out: list[tuple[int, int]] = []
    start = None
    for i in range(n):
        if ok[i] and start is not None and breaks[i]:
            out.append((start, i))
            start = None
        if ok[i] and start is None:
            start = i
        elif not ok[i] and start is not None:
            out.append((start, i))
            start = None
    if start is not None:
        out.append((start, n))
    return out


def dilate_mask(t: ArrayLike, mask: ArrayLike, margin: float) -> NDArray[np.bool_]:
    """Widen every run of True in ``mask`` (n,) by ``margin`` seconds on each side.

    Parameters
    ----------
    t : array-like, shape (n,)
        Time stamps [s], increasing.
    mask : array-like of bool, shape (n,)
    margin : float
        [s]; 0 returns a copy.

    Returns
    -------
    ndarray of bool, shape (n,)

    Examples
    --------
    >>> dilate_mask([0.0, 0.1, 0.2, 0.3, 0.4], [False, False, True, False, False], 0.1).tolist()
    [False, True, True, True, False]
    """
    t = np.asarray(t, dtype=np.float64)
    m = np.asarray(mask, bool)
    out = m.copy()
    if margin <= 0 or not np.any(m):
        return out
    edges = np.flatnonzero(np.diff(np.r_[False, m, False].astype(np.int8)))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        lo = np.searchsorted(t, t[a] - margin - 1e-12, side="left")
        hi = np.searchsorted(t, t[b - 1] + margin + 1e-12, side="right")
        out[lo:hi] = True
    return out


def lowpass(
    t: ArrayLike,
    x: ArrayLike,
    *,
    cutoff: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_ORDER,
    valid: ArrayLike | None = None,
    max_gap: float | None = None,
) -> NDArray[np.float64]:
    """Zero-phase Butterworth low-pass of a sampled signal, stretch by stretch.

    Parameters
    ----------
    t : array-like, shape (n,)
        Time stamps [s], increasing; the sample rate of each stretch is the
        inverse of its median time step.
    x : array-like, shape (n,) or (n, k)
        Signal, e.g. a wrench (n, 6) [N, N·m] or joint angles (n, 6) [rad].
    cutoff : float
        Cut-off frequency [Hz] (-3 dB of the single pass, -6 dB of the
        forward-backward pass). Must be below the Nyquist frequency.
    order : int
        Butterworth order of the single pass.
    valid : array-like of bool, shape (n,), optional
        Samples to use; rows where it is False, or that hold NaN/Inf, are
        not fed to the filter and come back as NaN.
    max_gap : float, optional
        Time step [s] above which the signal is split (see :func:`stretches`).

    Returns
    -------
    ndarray, shape like ``x``
        Filtered signal; NaN in invalid rows. Stretches too short for the
        filter's edge padding are filtered with shorter padding; single
        samples are returned unchanged.

    Raises
    ------
    ValueError
        On a non-positive cut-off or one at or above the Nyquist frequency of
        a stretch, or on mismatched shapes.

    Examples
    --------
    A constant passes unchanged:

    >>> t = np.arange(200) * 0.005
    >>> np.allclose(lowpass(t, np.full((200, 6), 2.0)), 2.0)
    True
    """
    from scipy.signal import butter, sosfiltfilt

    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"t: expected shape (n,), got {t.shape}")
    if x.ndim not in (1, 2) or x.shape[0] != t.shape[0]:
        raise ValueError(f"x: expected shape ({t.shape[0]},) or ({t.shape[0]}, k), got {x.shape}")
    if not cutoff > 0:
        raise ValueError(f"cutoff: expected a positive frequency [Hz], got {cutoff!r}")
    if int(order) != order or order < 1:
        raise ValueError(f"order: expected a positive integer, got {order!r}")
    finite = np.isfinite(x) if x.ndim == 1 else np.isfinite(x).all(axis=1)
    ok = finite if valid is None else finite & np.asarray(valid, bool)
    out = np.full_like(x, np.nan)
    for start, stop in stretches(t, ok, max_gap):
        seg = x[start:stop]
        m = stop - start
        if m < 2:
            out[start:stop] = seg
            continue
        fs = 1.0 / float(np.median(np.diff(t[start:stop])))
        if cutoff >= fs / 2:
            raise ValueError(
                f"cutoff: expected below the Nyquist frequency {fs / 2:g} Hz of the "
                f"samples {start}..{stop - 1}, got {cutoff:g} Hz"
            )
        sos = butter(int(order), cutoff, btype="low", fs=fs, output="sos")
        padlen = min(3 * (2 * sos.shape[0] + 1), m - 1)
        out[start:stop] = sosfiltfilt(sos, seg, axis=0, padlen=padlen)
    return out


def lowpass_wrench(
    t: ArrayLike,
    wrench: ArrayLike,
    *,
    cutoff: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_ORDER,
    valid: ArrayLike | None = None,
    max_gap: float | None = None,
) -> NDArray[np.float64]:
    """Zero-phase low-pass of wrenches (n, 6) [N, N·m]; see :func:`lowpass`.

    Examples
    --------
    >>> t = np.arange(400) * 0.005
    >>> w = np.zeros((400, 6)); w[:, 2] = np.sin(2 * np.pi * 1.0 * t)
    >>> bool(np.max(np.abs(lowpass_wrench(t, w)[50:-50, 2] - w[50:-50, 2])) < 0.01)
    True
    """
    from surfid._validate import as_wrench

    w = as_wrench(wrench)
    if w.ndim != 2:
        raise ValueError(f"wrench: expected shape (n, 6), got {w.shape}")
    return lowpass(t, w, cutoff=cutoff, order=order, valid=valid, max_gap=max_gap)


__all__ = [
    "DEFAULT_CUTOFF_HZ",
    "DEFAULT_ORDER",
    "dilate_mask",
    "lowpass",
    "lowpass_wrench",
    "stretches",
]
