"""Integrated autocorrelation time of residuals in time order (the effective sample size).
"""

from __future__ import annotations

import numpy as np


def autocorrelation_time(r: np.ndarray, max_lag: int | None = None) -> float:
    """Integrated autocorrelation time ``1 + 2 Σ ρ_k`` of a series (>= 1).

    The sum runs over lags ``k >= 1`` until the first non-positive
    autocorrelation (Geyer's initial positive sequence, simplified) or
    ``max_lag`` (default n / 10). The variance of a mean of n correlated
    values is that of n / tau independent ones.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> round(autocorrelation_time(rng.normal(size=20000)), 1)
    1.0
    >>> x = np.repeat(rng.normal(size=2000), 10)  # blocks of 10 equal values
    >>> 8 < autocorrelation_time(x) < 12
    True
    """
    x = np.asarray(r, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = x.size
    if n < 8:
        return 1.0
    x = x - x.mean()
    var = float(x @ x)
    if var <= 0.0:
        return 1.0
    m = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(x, m)
    acf = np.fft.irfft(f * np.conj(f), m)[:n] / var
    k_max = max(1, n // 10) if max_lag is None else int(max_lag)
    tau = 1.0
    for k in range(1, min(k_max, n - 1) + 1):
        if acf[k] <= 0.0:
            break
        tau += 2.0 * float(acf[k])
    return max(tau, 1.0)
