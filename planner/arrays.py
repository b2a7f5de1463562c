"""The array types every numerical module of lowobs annotates with."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: A numpy array of float64 (positions, times, coefficients, ...).
FloatArray = NDArray[np.float64]
#: A numpy array of indices (samples picked out of a flight, ...).
IntArray = NDArray[np.intp]
