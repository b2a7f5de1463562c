"""Detection of the aircraft by one radar: engagement-zone masking of a guidance model's PD."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

#: Engagement radius that fits the paper's three figures (docs/facts.md: engagement zones).
DEFAULT_ENGAGEMENT_RADIUS_KM = 40.0
#: The most one scan detects: Table 2's top column. The evaluator caps PD here before
#: -ln(1 - PD), the optimiser's integrand does the same, and the monotone detection network's
#: output saturates at it.
PD_CAP = 0.99


def engagement_masked_pd(
    pd: ArrayLike, horizontal_range_km: ArrayLike, engagement_radius_km: float
) -> NDArray[np.float64]:
    """Zero PD outside the radar's engagement zone (the reference-evaluator rule).

    Parameters
    ----------
    pd
        Probability of detection from a guidance model.
    horizontal_range_km
        Ground distance from the aircraft to the radar.
    engagement_radius_km
        Radius of the engagement zone; PD counts only at horizontal distances up to it.

    Returns
    -------
    numpy.ndarray
        PD where inside the zone, 0 outside.
    """
    if engagement_radius_km <= 0:
        raise ValueError(
            f"engagement_radius_km: got {engagement_radius_km!r}, expected a positive radius in km"
        )
    pd_arr, h = np.broadcast_arrays(
        np.asarray(pd, dtype=float), np.asarray(horizontal_range_km, dtype=float)
    )
    out: NDArray[np.float64] = np.where(h > engagement_radius_km, 0.0, pd_arr)
    return out


def probability_not_detected(pd_per_radar: Any) -> NDArray[np.float64]:
    """PND = prod_k (1 - PD_k) (Eq. 16); radars along the last axis."""
    out: NDArray[np.float64] = np.prod(1.0 - np.asarray(pd_per_radar, dtype=float), axis=-1)
    return out
