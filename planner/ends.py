"""Where the flight ends: the points the planned route gains after the scenario's last one.

A mission ends in a loiter (:class:`planner.scenario.MissionEnds`), never in the autopilot's own
return. The loiter is at the route's last point unless its circle would cut an engagement zone;
then it moves to the nearest point whose circle clears every zone, and the way there is one more
planned leg. With ``finish = "return"`` the route comes back to its first point and loiters
there (moved the same way if that circle cuts a zone).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import shapely
import shapely.ops

from planner.scenario import RoutePoint, Scenario

#: Margin beyond the inflated zones at which a moved loiter is put (km), so it is clearly out.
_CLEARANCE_KM = 0.01
_CIRCLE_SEGMENTS = 64


@dataclass(frozen=True)
class Loiter:
    """The final loiter: its centre in the local frame and its radius."""

    north_km: float
    east_km: float
    radius_km: float


def _zones_inflated_by(scenario: Scenario, radius_km: float) -> shapely.Geometry:
    """Every engagement zone grown by the loiter radius: where a loiter centre must not be."""
    discs = [
        shapely.Point(radar.north_km, radar.east_km).buffer(
            radar.engagement_radius_km + radius_km, quad_segs=_CIRCLE_SEGMENTS // 4
        )
        for radar in scenario.radars
    ]
    return shapely.union_all(discs)


def clear_loiter_point(
    scenario: Scenario, point: RoutePoint, radius_km: float
) -> tuple[float, float]:
    """Return ``point`` if a loiter of ``radius_km`` there clears every zone, else the nearest such.

    The polygon approximation of each circle lies inside the circle, so the result is pushed out
    by a small margin along the way it moved.
    """
    forbidden = _zones_inflated_by(scenario, radius_km)
    here = shapely.Point(point.north_km, point.east_km)
    if forbidden.is_empty or not forbidden.intersects(here):
        return point.north_km, point.east_km
    exit_point = shapely.ops.nearest_points(forbidden.boundary, here)[0]
    dn, de = exit_point.x - here.x, exit_point.y - here.y
    length = max((dn * dn + de * de) ** 0.5, 1e-12)
    # A polygon edge lies up to R (1 - cos(pi / n)) inside its circle of radius R.
    biggest = max(r.engagement_radius_km for r in scenario.radars) + radius_km
    margin = _CLEARANCE_KM + biggest * (1 - math.cos(math.pi / _CIRCLE_SEGMENTS))
    return exit_point.x + dn / length * margin, exit_point.y + de / length * margin


def flown_route(scenario: Scenario) -> list[RoutePoint]:
    """Return the route the mission flies: the scenario's, then the way to the final loiter."""
    route = list(scenario.route)
    radius = scenario.loiter_radius_km
    if scenario.ends.finish == "return":
        home = route[0]
        route.append(home.model_copy(update={"name": f"return {home.name}".strip()}))
    last = route[-1]
    north, east = clear_loiter_point(scenario, last, radius)
    if (north, east) != (last.north_km, last.east_km):
        route.append(RoutePoint(name=f"loiter clear of zones after {last.name}".strip(),
                                north_km=north, east_km=east))  # fmt: skip
    return route
