"""The mock's AUTO mode: the mission it holds, flown item by item as its profile's autopilot does.

:class:`AutoMode` starts a flight at the first navigation item (a take-off from home on the
ground, anything else in the air at that item), steps the flight model toward the active item,
runs the DO_CHANGE_SPEED items on the way, reports MISSION_ITEM_REACHED, and after the last item
flies what the autopilot does then (ArduPilot: RTL home and loiter; PX4: loiter where it is). It
keeps the flight's record (:mod:`sitl_mock.flight_record`: its track, recorded by the
vehicle's flight loop).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from planner.arrays import FloatArray
from planner.geodesy import geodetic_to_local
from planner.scenario import Origin
from service.mavlink.dialect import mavlink
from service.mavlink.items import MissionItem
from service.mavlink.link import MavlinkLink
from sitl_mock.autopilot import (
    NAV_COMMANDS,
    mode_heartbeat,
)
from sitl_mock.config import VehicleConfig
from sitl_mock.flight import FixedWingModel
from sitl_mock.flight_record import FlightRecord
from sitl_mock.held_mission import MissionState
from sitl_mock.speed_commands import SpeedCommands


class AutoMode:
    """The held mission flown on ``model``, its progress in ``state``, reported on ``link``.

    :meth:`start` and :meth:`step` take ``state.lock`` themselves (a re-entrant lock: the
    vehicle's arming and start commands call :meth:`start` holding it already).
    """

    def __init__(
        self,
        config: VehicleConfig,
        state: MissionState,
        model: FixedWingModel,
        link: MavlinkLink,
    ) -> None:
        self.config, self.state, self.model, self.link = config, state, model, link
        #: The DO_CHANGE_SPEED items run so far.
        self.speeds = SpeedCommands(config)
        #: The flight flown: its home, its track, when its mission finished.
        self.record = FlightRecord(model)
        #: What it flies after the mission: None, or ("rtl" | "loiter", centre in metres).
        self._after_mission: tuple[str, FloatArray] | None = None
        self._nav_cache: tuple[Any, FloatArray] = (None, np.zeros(2))

    def nav_indices(self) -> list[int]:
        """Return the indices of the navigation items it flies (ArduPilot: not the home slot)."""
        return [
            i for i, it in enumerate(self.state.mission)
            if it.command in NAV_COMMANDS and not (self.config.autopilot == "ardupilot" and i == 0)
        ]  # fmt: skip

    def start(self) -> bool:
        """Fly from the first navigation item.

        A take-off starts from home on the ground, anything else in the air at the first item;
        that point is the local frame's origin either way.
        """
        state = self.state
        with state.lock:
            navs = self.nav_indices()
            first = state.mission[navs[0]]
            takeoff = first.command == mavlink.MAV_CMD_NAV_TAKEOFF
            if takeoff and self.config.autopilot == "ardupilot":
                at = state.mission[0]  # the home slot: where the mock stands
            else:
                at = first
            self.record.begin(Origin(lat_deg=at.lat_deg, lon_deg=at.lon_deg, alt_m=0.0))
            state.home = (at.lat_deg, at.lon_deg, 0.0)  # as ArduPilot sets home at arming
            if takeoff:
                heading = math.radians(self.config.home_heading_deg)
                self.model.reset(heading, 0.0)
                self.model.speed_m_s = 0.0
            else:
                heading = self.model.heading_rad
                following = [i for i in navs if i > navs[0]]
                if following:
                    target, _ = self._nav_position(state.mission[following[0]])
                    heading = math.atan2(target[1], target[0])
                self.model.reset(heading, first.z)
            for it in state.mission[: navs[0]]:
                self.run_do(it)
            if not takeoff:
                self.model.speed_m_s = self.model.commanded_speed_m_s
            state.current = navs[0]
            state.active = first
            state.reached, state.reached_at_s = [], []
            state.complete = False
            state.loitering = False
            self._after_mission = None
            state.flying = True
            self.link.set_heartbeat(mode_heartbeat(self.config.autopilot, auto=True, armed=True))
            state.events.append(f"flight started at item {state.current}")
            return True

    def _nav_position(self, item: MissionItem) -> tuple[FloatArray, float]:
        home = self.record.home
        assert home is not None
        key = (item.seq, item.x, item.y)
        if self._nav_cache[0] != key:
            n, e, _ = geodetic_to_local(home, item.lat_deg, item.lon_deg)
            self._nav_cache = (key, np.array([float(n), float(e)]) * 1000.0)
        return self._nav_cache[1], float(item.z)

    def run_do(self, item: MissionItem) -> None:
        """Run a DO item as the autopilot of the profile does (DO_CHANGE_SPEED only)."""
        ignored = self.speeds.run(item)
        if ignored is not None:
            self.state.events.append(ignored)
        self._update_speed_command()

    def _update_speed_command(self) -> None:
        """Command the airspeed the speed items ask for, for the ground speed flown now."""
        model = self.model
        model.commanded_speed_m_s = self.speeds.airspeed_m_s(
            model.speed_m_s, model.ground_speed_m_s
        )

    def track_from_here(self) -> None:
        """Track the next segment from where the aircraft is (ArduPlane after a set-current)."""
        self.model.segment_start_m = None  # the next step starts the segment at its position

    def _advance(self) -> None:
        """Move past the current item (report it reached); run DO items on the way."""
        state = self.state
        with state.lock:
            reached = state.current
            state.reached.append(reached)
            state.reached_at_s.append(self.model.sim_time_s)
            # ArduPilot sends one MISSION_ITEM_REACHED per step with the index of the last item
            # completed in it, so a DO item right after the waypoint reports its own seq
            # (GCS_Frontend::send_mission_item_reached_message; seen on SITL). PX4: the waypoint.
            completed = reached
            while True:
                state.current += 1
                if state.current >= len(state.mission):
                    state.current = len(state.mission) - 1
                    state.complete = True
                    self.record.finish()
                    self._mission_complete()
                    break
                item = state.mission[state.current]
                if item.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                    # The planned flight is over: what follows circles for ever.
                    state.loitering = True
                    self.record.finish()
                    state.events.append(f"loitering at item {item.seq}")
                if item.command in NAV_COMMANDS:
                    state.active = item
                    break
                self.run_do(item)
                completed = item.seq
            ardupilot = self.config.autopilot == "ardupilot"
            self.link.send("mission_item_reached", completed if ardupilot else reached)

    def _mission_complete(self) -> None:
        """ArduPilot: "Mission complete, changing mode to RTL"; PX4: loiter where it is."""
        state = self.state
        if self.config.autopilot == "ardupilot":
            self._after_mission = ("rtl", np.zeros(2))
            state.events.append("mission complete, changing mode to RTL")
        else:
            self._after_mission = ("loiter", self.model.position_m.copy())
            state.events.append("mission complete, loitering")
        self.link.set_heartbeat(
            mode_heartbeat(self.config.autopilot, auto=False, armed=True, rtl=True)
        )

    def step(self, dt_s: float) -> None:
        """Fly ``dt_s`` of simulated time toward the active item (or after the mission)."""
        self._update_speed_command()
        model, radius = self.model, self.config.loiter_radius_m
        if self._after_mission is not None:
            _, centre = self._after_mission
            model.loiter_step(dt_s, centre, radius, model.alt_m)
            return
        with self.state.lock:
            item = self.state.active or self.state.mission[self.state.current]
            target, alt = self._nav_position(item)
        if item.command == mavlink.MAV_CMD_NAV_TAKEOFF:
            if model.takeoff_step(dt_s, alt, 1.1 * self.config.airspeed_min_m_s):
                self._advance()
        elif item.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            model.loiter_step(dt_s, target, abs(item.param3) or radius, alt)
        elif model.step(dt_s, target, alt, item.param2):
            self._advance()
