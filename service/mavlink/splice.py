"""A new remainder spliced into the mission a vehicle flies, so that it goes on without a stop.

The mission in force keeps every item up to the segment the handover point lies on; that
segment's waypoint is replaced by one at the handover point (on the same line, so the vehicle's
course does not change), and the remainder's items follow. The handover waypoint takes the seq
of the waypoint it replaces, so a vehicle flying that segment has it as its current item. A
handover point within :data:`MIN_HANDOVER_SEGMENT_M` past the segment's first waypoint is not
made a waypoint: that waypoint is the handover's, and the remainder's second follows it.

What each autopilot then does (observed on ArduPlane SITL; PX4 from its source, see
``tests/test_inflight_upload.py``): ArduPilot keeps flying the item it flew before the upload,
to its old position, unless the current item is set again, so :func:`needs_set_current` says
when to send MISSION_SET_CURRENT; PX4 keeps its index and flies the new item there at once,
unless an uploaded item is flagged ``current`` (it would jump there), so no item is flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from service.mavlink.conversion import (
    MissionConversion,
    Waypoint,
    acceptance_radius_m,
    turn_angles_rad,
    waypoint_seqs,
)
from service.mavlink.items import MAV_CMD_NAV_TAKEOFF, MissionItem, Profile

#: A handover point closer than this (m) past the waypoint before it is not made a waypoint of
#: its own: that waypoint is the handover's, and the vehicle flies from it straight to the
#: remainder's second. (A 30 m segment there had the mock, aiming at a waypoint that close from
#: up to 90 m off the line, bank hard: a turn of 0.62 of the minimum radius at the handover on
#: fig9; 0.78 with this rule, the unspliced flight's own tightest.)
MIN_HANDOVER_SEGMENT_M = 100.0


class SpliceError(ValueError):
    """A splice that cannot be made (the handover outside the mission in force's waypoints)."""


class MissionInForce(Protocol):
    """What a splice needs of the mission on the vehicle: its items and its waypoints."""

    @property
    def items(self) -> list[MissionItem]:
        """The items, as uploaded."""

    @property
    def waypoints(self) -> list[Waypoint]:
        """The waypoints behind the NAV_WAYPOINT items, in order, with their planned times."""


@dataclass(frozen=True)
class SplicedMission:
    """The mission to upload: the one in force up to the handover, then the remainder.

    Attributes
    ----------
    items
        Every item, seq from 0, none flagged current.
    waypoints
        The waypoints behind the NAV_WAYPOINT items (planned times included), for the next splice.
    handover_seq
        Seq of the NAV_WAYPOINT at the handover point (or the one just before it, see
        :data:`MIN_HANDOVER_SEGMENT_M`).
    remainder
        The remainder's own conversion (its speed commands, loiter and scores).
    profile
        The autopilot profile of the items.
    handover_kept
        Whether the item at ``handover_seq`` is the mission in force's own, unchanged (a
        handover at or just past one of its waypoints).
    """

    items: list[MissionItem]
    waypoints: list[Waypoint]
    handover_seq: int
    remainder: MissionConversion
    profile: Profile
    handover_kept: bool = False

    def needs_set_current(self, current_seq: int) -> bool:
        """Whether the vehicle, at ``current_seq`` after the upload, must be told its item again.

        ArduPilot flies on to the old item at its index until it reaches it: at the handover
        item that is the old segment's end, beyond the handover point. PX4 flies the new item.
        Where the handover item is the one in force, the old item is the new one: a set-current
        would only make ArduPlane track it afresh from where the aircraft is (a chord of the
        turn it flies, banked into at the L1 law's rate).
        """
        return (
            self.profile == "ardupilot"
            and current_seq == self.handover_seq
            and not self.handover_kept
        )

    def missed(self, current_seq: int) -> bool:
        """Whether a vehicle at ``current_seq`` is past the handover item (the splice is late)."""
        return current_seq > self.handover_seq


def splice_mission(
    in_force: MissionInForce, remainder: MissionConversion, handover_time_s: float
) -> SplicedMission:
    """Return ``in_force`` until the handover, then ``remainder`` (whose first waypoint is it).

    Parameters
    ----------
    in_force
        The mission on the vehicle (a conversion, or the last splice).
    remainder
        The conversion of :func:`planner.remainder.remainder_plan`, same profile.
    handover_time_s
        Mission time of the handover (the remainder's first waypoint).

    Raises
    ------
    SpliceError
        For a handover before the in-force mission's first waypoint or after its last.
    """
    profile = remainder.options.profile
    seqs = waypoint_seqs(in_force.items, profile)
    times = [w.t_s for w in in_force.waypoints]
    if not times[0] < handover_time_s < times[-1]:
        raise SpliceError(
            f"handover_time_s: got {handover_time_s:.6g}, expected a time between the mission's "
            f"first and last waypoints ({times[0]:.6g}, {times[-1]:.6g}) s"
        )
    # The segment m -> m + 1 the handover lies on.
    m = max(i for i, t in enumerate(times) if t <= handover_time_s)
    firsts = waypoint_seqs(remainder.items, profile)
    if any(it.command == MAV_CMD_NAV_TAKEOFF for it in remainder.items[: firsts[0]]):
        raise SpliceError("remainder: got a take-off, expected a remainder flown in the air")
    before, at = in_force.waypoints[m], remainder.waypoints[0]
    short_m = 1000.0 * math.dist((before.north_km, before.east_km), (at.north_km, at.east_km))
    if short_m < MIN_HANDOVER_SEGMENT_M and len(firsts) > 1:
        # Waypoint m is the handover waypoint: the mission in force through it, then the
        # remainder after its first waypoint (the commands that follow that one included).
        kept = [replace(it, current=0) for it in in_force.items[: seqs[m] + 1]]
        items = remainder.items[firsts[0] + 1 :]
        waypoints = [*in_force.waypoints[: m + 1], *remainder.waypoints[1:]]
        handover_seq, handover_kept = seqs[m], True
    else:
        kept = [replace(it, current=0) for it in in_force.items[: seqs[m + 1]]]
        # The handover waypoint is the remainder's first, which its conversion gave the floor's
        # acceptance radius (no turn into it); here the turn is the one from the old segment
        # onto the remainder's, and the radius is that turn's lead, as at any other waypoint.
        acceptance_m = _joint_acceptance_m(before, remainder, profile)
        items = [replace(remainder.items[firsts[0]], param2=round(acceptance_m, 1))]
        items += remainder.items[firsts[0] + 1 :]
        waypoints = [
            *in_force.waypoints[: m + 1],
            replace(remainder.waypoints[0], acceptance_m=acceptance_m),
            *remainder.waypoints[1:],
        ]
        handover_seq, handover_kept = len(kept), False
    tail = [replace(it, seq=len(kept) + k, current=0) for k, it in enumerate(items)]
    return SplicedMission(kept + tail, waypoints, handover_seq, remainder, profile, handover_kept)


def _joint_acceptance_m(before: Waypoint, remainder: MissionConversion, profile: Profile) -> float:
    """Return the acceptance radius of the remainder's first waypoint, reached from ``before``."""
    points = [before, *remainder.waypoints[:2]]
    if len(points) < 3:
        return remainder.waypoints[0].acceptance_m
    turn = float(turn_angles_rad(np.array([(w.north_km, w.east_km) for w in points]))[1])
    radius_km = remainder.plan.scenario.vehicle.min_turn_radius_km
    return acceptance_radius_m(turn, radius_km, profile)
