"""timebase.median: numpy.median's value, bit for bit, without importing numpy.ma."""

from __future__ import annotations

import numpy as np
import pytest

from surfid.io.timebase import median


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 10, 11, 1000, 1001])
def test_median_is_numpy_median(rng, n):
    for scale in (1e-3, 1.0, 1e6):
        x = rng.normal(size=n) * scale
        if n > 3:
            x[n // 3] = np.inf
        assert np.float64(median(x)).tobytes() == np.float64(np.median(x)).tobytes()


def test_median_of_nan_is_nan():
    assert np.isnan(median(np.array([1.0, np.nan, 2.0])))
