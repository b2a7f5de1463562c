"""The vehicle's limits checked on a flight's samples: one check for legs, missions and waypoints.

The NLP holds speed and curvature at its limit points only; between them a spline can overshoot.
Every flight lowobs reports (a solved leg, a whole mission, the track through the waypoints it
uploads) is therefore checked here on samples at most :data:`MAX_SAMPLE_SPACING_S` apart, and
the leg solver adds limit points where this check finds a breach (:mod:`planner.leg.refinement`).
"""

from __future__ import annotations

import numpy as np
from pydantic.dataclasses import dataclass as pydantic_dataclass

from planner.arrays import FloatArray, IntArray
from planner.scenario import Vehicle
from planner.track import MAX_SAMPLE_SPACING_S, TrackSamples, curvature_per_km

#: Breaches the leg solver repairs (fractions): speed more than 0.5 % outside its bounds, or a
#: curvature more than 1 % above the minimum radius's. That is half of the acceptance bounds
#: reported to users (1 % and 2 %, :meth:`LimitMargins.holds`), so a leg left unrepaired keeps
#: half its room. Measured on fig9: repairing from 0.2 % / 0.5 % re-solved five candidates for
#: breaches all but one of which the acceptance bounds already allowed, at 1.4 s of solves and
#: a higher cost on every one; the change cut fig9's IPOPT iterations from 1,079 to 911.
SPEED_REPAIR_TOLERANCE = 5e-3
TURN_RADIUS_REPAIR_TOLERANCE = 1e-2


@pydantic_dataclass(frozen=True)
class LimitMargins:
    """A flight's worst margins against the vehicle's limits, on samples <= 1 s apart.

    Attributes
    ----------
    speed_max_ratio
        Highest speed / ``speed_max_km_s`` (the limit holds at <= 1).
    speed_min_ratio
        Lowest speed / ``speed_min_km_s`` (the limit holds at >= 1).
    curvature_ratio
        Highest curvature x ``min_turn_radius_km``, i.e. minimum radius / tightest turn's
        radius (the limit holds at <= 1; 0 for a straight flight).
    sample_spacing_s
        The largest spacing of the samples checked.
    """

    speed_max_ratio: float
    speed_min_ratio: float
    curvature_ratio: float
    sample_spacing_s: float

    @property
    def turn_radius_ratio(self) -> float:
        """Tightest turn radius / ``min_turn_radius_km`` (inf for a straight flight)."""
        return 1.0 / self.curvature_ratio if self.curvature_ratio > 0 else float("inf")

    def holds(self, speed_tolerance: float = 0.01, turn_radius_tolerance: float = 0.02) -> bool:
        """Whether speed is within ``speed_tolerance`` of its bounds and turns within theirs."""
        return (
            self.speed_max_ratio <= 1 + speed_tolerance
            and self.speed_min_ratio >= 1 - speed_tolerance
            and self.curvature_ratio * (1 - turn_radius_tolerance) <= 1
        )


def limit_margins(
    samples: TrackSamples, vehicle: Vehicle, curvature_per_km_: FloatArray | None = None
) -> LimitMargins:
    """Return the worst margins of ``samples`` (curvature from the samples unless given).

    Raises
    ------
    ValueError
        When the samples are farther apart than :data:`MAX_SAMPLE_SPACING_S`: a check on a
        coarser grid would miss the breaches it exists to find.
    """
    spacing = float(np.max(np.diff(samples.t_s))) if samples.t_s.size > 1 else 0.0
    if spacing > MAX_SAMPLE_SPACING_S + 1e-9:
        raise ValueError(
            f"samples: got spacing up to {spacing:.3g} s, expected <= {MAX_SAMPLE_SPACING_S} s"
        )
    speed = samples.speed_km_s
    curvature = curvature_per_km(samples) if curvature_per_km_ is None else curvature_per_km_
    return LimitMargins(
        speed_max_ratio=float(np.max(speed)) / vehicle.speed_max_km_s,
        speed_min_ratio=float(np.min(speed)) / vehicle.speed_min_km_s,
        curvature_ratio=float(np.max(np.abs(curvature))) * vehicle.min_turn_radius_km,
        sample_spacing_s=spacing,
    )


def stretch_margins(
    samples: TrackSamples, vehicle: Vehicle, start_s: float, end_s: float
) -> LimitMargins:
    """Return the worst margins of the stretch ``start_s`` .. ``end_s`` of the flight ``samples``.

    The curvature is differenced along the whole flight and then cut to the stretch, so a turn
    reads the same whichever window it falls in. Cut first, a window would read its first and
    last samples with one-sided differences, over half the base of the central ones. Seen on a
    live fig9 flight's 1 s samples: 0.990 of the minimum radius at a window's first sample, where
    the flight's central difference reads 1.015. The window began 2 s after T1's turn.
    """
    keep = samples.within(start_s, end_s)
    return limit_margins(samples.between(start_s, end_s), vehicle, curvature_per_km(samples)[keep])


def limit_breaches(
    speed_km_s: FloatArray, curvature_per_km_: FloatArray, vehicle: Vehicle, most: int
) -> IntArray:
    """Return the indices of the worst separate breaches of a sampled flight (at most ``most``).

    A breach is a local peak of the relative excess over a bound: speed above the maximum or
    below the minimum by more than :data:`SPEED_REPAIR_TOLERANCE`, or curvature above
    1 / ``min_turn_radius_km`` by more than :data:`TURN_RADIUS_REPAIR_TOLERANCE`. Each kind is
    peaked separately (a turn and the speed dip inside it are two breaches), worst first.
    """
    excesses = (
        (speed_km_s / vehicle.speed_max_km_s - 1.0, SPEED_REPAIR_TOLERANCE),
        (1.0 - speed_km_s / vehicle.speed_min_km_s, SPEED_REPAIR_TOLERANCE),
        (
            np.abs(curvature_per_km_) * vehicle.min_turn_radius_km - 1.0,
            TURN_RADIUS_REPAIR_TOLERANCE,
        ),
    )
    # Imported here: scipy.signal brings scipy.stats, 1.2 s of every process's start (the
    # service's, the CLI's, each test server's), and only a limit check needs it.
    from scipy.signal import find_peaks

    found: list[tuple[float, int]] = []
    for excess, tolerance in excesses:
        # Pad with -inf so a breach at either end is a peak too.
        padded = np.concatenate([[-np.inf], excess, [-np.inf]])
        peaks, _ = find_peaks(padded, height=tolerance)
        found += [(float(excess[i - 1]), int(i - 1)) for i in peaks]
    found.sort(reverse=True)
    out: IntArray = np.array(sorted({i for _, i in found[:most]}), dtype=np.intp)
    return out
