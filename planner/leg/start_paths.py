"""Sampled paths a leg's extra starts are fitted to: zone-free, around entered zones, straightened.

Geometry on the zones' circles (:mod:`planner.zone_free`, :mod:`planner.detour`), flown at top
speed with turns of twice the minimum radius; a leg's starts fit the NLP's spline to them
(:meth:`planner.leg.starts.StartStrategy.solve_path`).
"""

from __future__ import annotations

import math

import numpy as np

from planner.detour import DetourReport, straightened_samples, zone_disks, zone_free_flight
from planner.evaluation import FlightMetrics
from planner.leg.problem import LegBoundary
from planner.scenario import Scenario
from planner.track import TrackSamples
from planner.zone_free import inside_any

#: A leg whose zone-free pieces are flown more than this times their shortest zone-free path
#: gets one more start from its track with those pieces replaced by that path.
WASTE_LIMIT = 1.25

#: The zone-free start keeps this far (km) outside the zones: the NLP's zone edge is a tanh
#: 0.5 km wide, and from a start on the edge IPOPT stopped at a longer track (fig7: 1249.2
#: against 1240.3 at 2 km; 4 km took 39 iterations against 25).
ZONE_FREE_CLEARANCE_KM = 2.0


def initial_direction(boundary: LegBoundary) -> tuple[float, float] | None:
    """Return the unit (north, east) direction the leg must start in, or None when it is free."""
    heading = boundary.imposed_heading_rad
    return None if heading is None else (math.cos(heading), math.sin(heading))


def zone_free_path(
    scenario: Scenario, boundary: LegBoundary, t0_s: float, radars: list[int] | None = None
) -> TrackSamples | None:
    """Return the shortest flight from the leg's start to its end outside ``radars``' zones.

    Every radar's zone when ``radars`` is None; None where the straight line crosses none or
    no zone-free flight exists (an end inside a zone, or a wall of zones).
    """
    chosen = scenario.radars if radars is None else [scenario.radars[k] for k in radars]
    vehicle = scenario.vehicle
    return zone_free_flight(
        boundary.start_km, initial_direction(boundary), boundary.end_km, chosen,
        vehicle.speed_max_km_s, 2 * vehicle.min_turn_radius_km, t0_s, ZONE_FREE_CLEARANCE_KM,
    )  # fmt: skip


def around_path(
    scenario: Scenario, boundary: LegBoundary, flown: FlightMetrics, radars: list[int],
    t0_s: float,
) -> TrackSamples | None:  # fmt: skip
    """Return the flight around every zone neither end of the leg lies in, or None.

    Only where the flight scored as ``flown`` entered the zone of one of ``radars`` (a
    re-plan's new ones) that neither end lies in; zones an end lies in no flight can avoid.
    """
    ends = np.array([boundary.start_km, boundary.end_km])
    avoidable = [
        k for k, radar in enumerate(scenario.radars)
        if not inside_any(ends, zone_disks([radar]), slack_km=0.0).any()
    ]  # fmt: skip
    entered = [
        k for k in radars
        if k in avoidable
        and flown.radars[k].closest_horizontal_km < scenario.radars[k].engagement_radius_km
    ]  # fmt: skip
    return zone_free_path(scenario, boundary, t0_s, avoidable) if entered else None


def straightened_path(
    scenario: Scenario, samples: TrackSamples, detour: DetourReport
) -> TrackSamples | None:
    """Return ``samples`` with the zone-free pieces flown over :data:`WASTE_LIMIT` made shortest."""
    vehicle = scenario.vehicle
    return straightened_samples(
        samples, detour, scenario.radars, WASTE_LIMIT, vehicle.speed_max_km_s,
        2 * vehicle.min_turn_radius_km,
    )  # fmt: skip
