"""Where along the mission in force a vehicle is, as the plan's mission time, and back.

The vehicle flies the waypoint polyline, not the plan's clock: it may run early or late. Its
plan time is read off its position: projected onto the segment it flies (from the waypoint
before its current item to that item), and interpolated between the two waypoints' planned
times. That is the time a handover is counted from; :func:`line_position_km` is the inverse,
where on the polyline the vehicle is when its plan time reads a given time.
"""

from __future__ import annotations

import bisect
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


def line_position_km(waypoints: Sequence[Waypoint], time_s: float) -> tuple[float, float]:
    """Return the point of the waypoint polyline whose plan time is ``time_s`` (north, east).

    The inverse of :func:`plan_time_s` on a segment: interpolated between the two waypoints'
    planned times, clamped to the first and last waypoints.
    """
    times = [w.t_s for w in waypoints]
    if time_s <= times[0]:
        return waypoints[0].north_km, waypoints[0].east_km
    if time_s >= times[-1]:
        return waypoints[-1].north_km, waypoints[-1].east_km
    ahead = bisect.bisect_right(times, time_s)
    a, b = waypoints[ahead - 1], waypoints[ahead]
    along = (time_s - a.t_s) / (b.t_s - a.t_s)
    return (
        a.north_km + along * (b.north_km - a.north_km),
        a.east_km + along * (b.east_km - a.east_km),
    )


#: The longest a handover is put off (mission s) to fall on a waypoint of the mission in force.
#: There the splice keeps that waypoint's item as it is (its acceptance radius the lead of the
#: turn there), and the vehicle flies on to it whatever its current item, with no set-current.
#: Measured on bench_live (10 flights each, the same telemetry): the tightest turn at a splice
#: between two waypoints of a turn 0.75-0.92 of the minimum radius (3 of 10 under 0.80), at a
#: waypoint at least 0.84. (Between them the new waypoint on the chord had the remainder's 30 m
#: floor radius then, not its turn's lead, which :func:`service.mavlink.splice.splice_mission`
#: now gives it.) A turn's waypoints are 3-8 s apart
#: (:func:`service.mavlink.conversion.densify_turns`); on a straight, where waypoints are far
#: apart, a handover between two is flown as the line it is.
HANDOVER_SNAP_S = 10.0


def snapped_handover_s(
    waypoints: Sequence[Waypoint], time_s: float, snap_s: float = HANDOVER_SNAP_S
) -> float:
    """Return ``time_s``, or the time of the first waypoint at or after it within ``snap_s``.

    The handover is never moved earlier: the lead before it is what re-planning and uploading
    need.
    """
    times = [w.t_s for w in waypoints]
    ahead = bisect.bisect_left(times, time_s)
    if ahead < len(times) - 1 and times[ahead] - time_s <= snap_s:
        return times[ahead]
    return time_s
