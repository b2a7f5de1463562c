"""The missions the mock holds, and what an upload, a clear or a new current item does to them.

What each autopilot does with a mission uploaded in flight, with a set-current and with a
read-back (seen on ArduPlane SITL, read in PX4's source), on the :class:`MissionState` the flight
thread shares; the protocol that carries them is :mod:`sitl_mock.mission_server`'s.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field, replace
from typing import Protocol

from service.mavlink.dialect import mavlink
from service.mavlink.items import MissionItem, read_back
from sitl_mock.autopilot import NAV_COMMANDS, Autopilot


@dataclass
class MissionState:
    """The mission the vehicle holds and where it is in it (shared with the flight thread)."""

    mission: list[MissionItem] = field(default_factory=list)
    #: The FENCE and RALLY missions (by MAV_MISSION_TYPE).
    others: dict[int, list[MissionItem]] = field(default_factory=dict)
    current: int = 0
    #: The navigation item being flown. ArduPilot keeps flying it when a new mission is uploaded
    #: in flight, until it is reached or the current item is set (seen on ArduPlane SITL).
    active: MissionItem | None = None
    flying: bool = False
    complete: bool = False
    #: In the mission's final NAV_LOITER_UNLIM.
    loitering: bool = False
    reached: list[int] = field(default_factory=list)
    #: Sim time (s from the flight's start) at which each of :attr:`reached` was reached.
    reached_at_s: list[float] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    #: (lat deg, lon deg, alt m) of the vehicle's home once it has one (set at the flight's start).
    home: tuple[float, float, float] | None = None
    lock: threading.RLock = field(default_factory=threading.RLock, repr=False)

    @property
    def mission_state(self) -> int:
        """MISSION_CURRENT's mission_state."""
        if self.complete:
            return int(mavlink.MISSION_STATE_COMPLETE)
        if self.flying:
            return int(mavlink.MISSION_STATE_ACTIVE)
        if self.mission:
            return int(mavlink.MISSION_STATE_NOT_STARTED)
        return int(mavlink.MISSION_STATE_NO_MISSION)


class VehicleCommands(Protocol):
    """What the server asks of the vehicle it serves."""

    def begin_flight(self) -> bool:
        """Start flying the mission from its first navigation item (False: nothing to fly)."""

    def arm(self, armed: bool) -> bool:
        """Arm or disarm (False: refused)."""

    def send_mission_current(self) -> None:
        """Report MISSION_CURRENT now."""

    def run_do(self, item: MissionItem) -> None:
        """Run a DO item (DO_CHANGE_SPEED) as the autopilot of the profile does."""

    def track_from_here(self) -> None:
        """Track the next segment from where the aircraft is, not from the last waypoint."""


class HeldMission:
    """The vehicle's missions (every type) with its autopilot's rules for changing them.

    Callers hold ``state.lock``.
    """

    def __init__(self, state: MissionState, vehicle: VehicleCommands, autopilot: Autopilot) -> None:
        self.state, self.vehicle, self.autopilot = state, vehicle, autopilot

    def stored(self, mission_type: int) -> list[MissionItem]:
        """Return the mission of ``mission_type`` held (empty where none)."""
        if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            return self.state.mission
        return self.state.others.get(mission_type, [])

    def store(self, mission_type: int, items: list[MissionItem]) -> None:
        """Hold ``items`` as the mission of ``mission_type`` (an accepted upload, or a clear)."""
        state = self.state
        if mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            state.others[mission_type] = items
            return
        state.mission = items
        if not (state.flying and items):
            state.current = 1 if self.autopilot == "ardupilot" and len(items) > 1 else 0
            return
        if self.autopilot == "ardupilot":
            # ArduPlane keeps its index and the command it runs: uploaded during AUTO at item
            # 22, it flew on to the old item 22's position, then item 24 of the new mission.
            state.current = min(state.current, len(items) - 1)
            return
        # PX4 takes the new mission's current item from the item uploaded with ``current``
        # set, else keeps its index (mavlink_mission.cpp, mission_base.cpp), and flies the
        # new item there at once.
        flagged = [it.seq for it in items if it.current]
        self.fly_from(flagged[0] if flagged else min(state.current, len(items) - 1))

    def clear(self, mission_type: int) -> None:
        """Hold no mission of ``mission_type`` (MISSION_CLEAR_ALL); a cleared mission stops."""
        self.store(mission_type, [])
        if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            state = self.state
            state.current, state.flying, state.active = 0, False, None

    def fly_from(self, seq: int) -> None:
        """Make ``seq`` current in flight: its DO items run, the next navigation item is flown."""
        state = self.state
        state.current = seq
        while state.mission[state.current].command not in NAV_COMMANDS:
            self.vehicle.run_do(state.mission[state.current])
            if state.current + 1 >= len(state.mission):
                break
            state.current += 1
        state.active = state.mission[state.current]

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (in flight: fly it afresh); False where there is none."""
        state = self.state
        if not 0 <= seq < len(state.mission):
            return False
        state.complete = False
        if state.flying:
            # Both autopilots start the item afresh (ArduPlane SITL: "Mission: 22 WP", then
            # it flew to the item's new position).
            state.events.append(f"current item set to {seq} in flight")
            self.fly_from(seq)
            if self.autopilot == "ardupilot":
                # From where it is: ArduPlane's set-current handlers clear
                # auto_state.next_wp_crosstrack, so set_next_WP takes prev_WP_loc =
                # current_loc, not the last waypoint reached (GCS_Mavlink.cpp, commands.cpp).
                self.vehicle.track_from_here()
        else:
            state.current = seq
        return True

    def read_back(self, item: MissionItem) -> MissionItem:
        """Return the item as this autopilot reports it (ArduPilot: its own home at seq 0)."""
        home = self.state.home
        if (
            self.autopilot == "ardupilot"
            and item.seq == 0
            and home is not None
            and (item.mission_type == mavlink.MAV_MISSION_TYPE_MISSION)
        ):
            lat, lon, alt = home
            item = replace(
                item, frame=mavlink.MAV_FRAME_GLOBAL, x=round(lat * 1e7), y=round(lon * 1e7), z=alt
            )
        return read_back(self.autopilot, item)
