"""Where along the mission in force a vehicle is, as the plan's mission time.

The vehicle flies the waypoint polyline, not the plan's clock: it may run early or late. Its
plan time is read off its position: projected onto the segment it flies (from the waypoint
before its current item to that item), and interpolated between the two waypoints' planned
times. That is the time a handover is counted from.
"""

from __future__ import annotations

import itertools
import math

from service.mavlink.items import MAV_CMD_NAV_WAYPOINT
from service.mavlink.splice import MissionInForce


def plan_time_s(
    mission: MissionInForce, ardupilot: bool, current_seq: int, north_km: float, east_km: float
) -> float:
    """Return the planned mission time at the vehicle's position on the segment it flies.

    Parameters
    ----------
    mission
        The mission on the vehicle (items and their waypoints).
    ardupilot
        Whether seq 0 is ArduPilot's home slot (not a waypoint).
    current_seq
        The vehicle's current item (MISSION_CURRENT).
    north_km, east_km
        The vehicle's position in the plan's local frame.
    """
    seqs = [
        it.seq for it in mission.items
        if it.command == MAV_CMD_NAV_WAYPOINT and not (ardupilot and it.seq == 0)
    ]  # fmt: skip
    waypoints = mission.waypoints
    # The waypoint the vehicle flies to: its current item's, or the next one after a DO item.
    ahead = next((i for i, seq in enumerate(seqs) if seq >= current_seq), len(seqs) - 1)
    if ahead == 0:
        return waypoints[0].t_s
    a, b = waypoints[ahead - 1], waypoints[ahead]
    dn, de = b.north_km - a.north_km, b.east_km - a.east_km
    length_sq = dn * dn + de * de
    if length_sq == 0.0:
        return b.t_s
    along = ((north_km - a.north_km) * dn + (east_km - a.east_km) * de) / length_sq
    along = min(max(along, 0.0), 1.0)
    return a.t_s + along * (b.t_s - a.t_s)


def segment_distance_km(mission: MissionInForce, north_km: float, east_km: float) -> float:
    """Return the distance of a point from the mission's waypoint polyline."""
    best = math.inf
    points = [(w.north_km, w.east_km) for w in mission.waypoints]
    for (an, ae), (bn, be) in itertools.pairwise(points):
        dn, de = bn - an, be - ae
        length_sq = dn * dn + de * de
        t = 0.0 if length_sq == 0 else ((north_km - an) * dn + (east_km - ae) * de) / length_sq
        t = min(max(t, 0.0), 1.0)
        best = min(best, math.hypot(an + t * dn - north_km, ae + t * de - east_km))
    return best
