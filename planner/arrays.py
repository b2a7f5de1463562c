"""The array types every numerical module of lowobs annotates with."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

#: A numpy array of float64 (positions, times, coefficients, ...).
FloatArray = NDArray[np.float64]
#: A numpy array of indices (samples picked out of a flight, ...).
IntArray = NDArray[np.intp]
#: A numpy array of booleans (which samples of a flight lie in a stretch of it, ...).
BoolArray = NDArray[np.bool_]


def vector(value: Any) -> FloatArray:
    """Return a CasADi DM (or anything array-like) as a flat float array."""
    out: FloatArray = np.asarray(value, dtype=float).ravel()
    return out
