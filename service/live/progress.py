"""Where along the mission in force a vehicle is, as the plan's mission time.

The vehicle flies the waypoint polyline, not the plan's clock: it may run early or late. Its
plan time is read off its position: projected onto the segment it flies (from the waypoint
before its current item to that item), and interpolated between the two waypoints' planned
times. That is the time a handover is counted from.
"""

from __future__ import annotations

from collections.abc import Sequence

from service.mavlink.conversion import Waypoint


def plan_time_s(
    waypoints: Sequence[Waypoint], seqs: Sequence[int], current_seq: int, north_km: float,
    east_km: float,
) -> float:  # fmt: skip
    """Return the planned mission time at the vehicle's position on the segment it flies.

    Parameters
    ----------
    waypoints, seqs
        The mission's waypoints and the seq of each one's NAV_WAYPOINT
        (:func:`service.mavlink.conversion.waypoint_seqs`; a live mission keeps them per
        mission, not per position).
    current_seq
        The vehicle's current item (MISSION_CURRENT).
    north_km, east_km
        The vehicle's position in the plan's local frame.
    """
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
