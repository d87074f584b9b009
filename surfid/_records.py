"""Read-only arrays and JSON-ready floats for the calibration result records.

The frozen dataclasses of :mod:`surfid.calibration` keep their arrays
read-only and write NaN as ``null`` in their ``to_dict``; these helpers do both.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


def frozen(x, dtype=np.float64) -> NDArray:
    """Read-only copy of ``x`` as ``dtype``."""
    arr = np.array(x, dtype=dtype)
    arr.setflags(write=False)
    return arr


def json_float(x: float) -> float | None:
    """JSON-ready float (None for NaN)."""
    x = float(x)
    return None if math.isnan(x) else x


def json_floats(xs) -> list[float | None]:
    """:func:`json_float` of every element of ``xs``, flattened."""
    return [json_float(x) for x in np.ravel(xs)]


def json_finite(x: float) -> float | None:
    """JSON-ready float (None for NaN and infinities, e.g. a condition number)."""
    x = float(x)
    return x if math.isfinite(x) else None
