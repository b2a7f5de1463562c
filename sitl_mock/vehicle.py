"""A mock fixed-wing vehicle that speaks the MAVLink mission protocol and flies what it holds.

Three parts, each in its module: the protocol server (:mod:`sitl_mock.mission_server`), the flight
model (:mod:`sitl_mock.flight`, pure kinematics) and telemetry (:mod:`sitl_mock.telemetry`).
:class:`MockVehicle` ties them to one MAVLink link and runs them in threads: on
MAV_CMD_MISSION_START (or a mode change to AUTO) it flies the mission item by item, runs its
DO_CHANGE_SPEED items on the way, reports MISSION_ITEM_REACHED, and records the flown track
(every simulated second).

Where the real autopilot of its profile differs from the spec, the mock does what the real one
does (checked against ArduPlane SITL, README there): a mission that starts with NAV_TAKEOFF
waits for arming and climbs along the home heading; DO_CHANGE_SPEED type 0 sets the target
airspeed (within AIRSPEED_MIN..MAX) and type 1 only a ground-speed floor on ArduPilot (ignored
on PX4); NAV_LOITER_UNLIM circles for ever; and after the last item ArduPilot switches to RTL and
flies straight home to loiter there (PX4 loiters where it is).
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from planner.arrays import FloatArray
from planner.geodesy import geodetic_to_local, local_to_geodetic
from planner.scenario import Origin
from service.mavlink.dialect import mavlink
from service.mavlink.envelope import ENVELOPE_PARAMETERS
from service.mavlink.items import MissionItem
from service.mavlink.link import Heartbeat, LinkTimeoutError, MavlinkLink
from service.mavlink.tracking import L1_DAMPING, L1_PERIOD_S
from sitl_mock.flight import AirframeLimits, FixedWingModel, L1Guidance
from sitl_mock.mission_server import (
    ARDUPLANE_AUTO,
    ARDUPLANE_RTL,
    HANDLED,
    NAV_COMMANDS,
    PX4_AUTO_LOITER,
    PX4_AUTO_MISSION,
    REQUEST_TIMEOUT_S,
    UPLOAD_TIMEOUT_S,
    Autopilot,
    MissionServer,
    MissionState,
)
from sitl_mock.telemetry import Telemetry


@dataclass(frozen=True)
class VehicleConfig:
    """What the mock is and how it behaves.

    Attributes
    ----------
    autopilot
        Heartbeat autopilot type and the profile's rules (ArduPilot: seq 0 is home; PX4:
        DO_CHANGE_SPEED only in MAV_FRAME_MISSION).
    capacity
        Most items it stores; a larger MISSION_COUNT gets NO_SPACE.
    time_scale
        Simulated seconds per wall second.
    max_bank_deg
        Bank-angle limit, which sets the turn-rate limit.
    cruise_speed_m_s
        Airspeed before any DO_CHANGE_SPEED (ArduPlane's AIRSPEED_CRUISE).
    airspeed_min_m_s, airspeed_max_m_s
        The limits its parameters report (with the bank limit: the envelope an upload checks);
        a commanded airspeed is clamped to them.
    wind_north_m_s, wind_east_m_s
        A steady wind, flown in and reported (WIND on ArduPilot, WIND_COV on PX4).
    l1_period_s, l1_damping
        How it tracks the segment to a waypoint (:class:`sitl_mock.flight.L1Guidance`;
        ArduPlane's ``NAVL1_PERIOD`` and ``NAVL1_DAMPING`` defaults).
    home_heading_deg
        Which way it points on the ground (a take-off climbs out along it).
    loiter_radius_m
        Where no item says: the radius it loiters at (ArduPlane's WP_LOITER_RAD).
    item_timeout_s
        Re-request period during an upload; None: its autopilot's (ArduPilot 1 s, PX4 250 ms).
    upload_timeout_s
        No item for this long and the vehicle gives the upload up, keeping its mission; None:
        its autopilot's (ArduPilot 8 s, ``MissionItemProtocol.h``; PX4 5 s,
        ``MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT``).
    """

    autopilot: Autopilot = "ardupilot"
    capacity: int = 724
    time_scale: float = 1.0
    max_bank_deg: float = 60.0
    cruise_speed_m_s: float = 200.0
    airspeed_min_m_s: float = 50.0
    airspeed_max_m_s: float = 300.0
    max_accel_m_s2: float = 5.0
    climb_rate_m_s: float = 5.0
    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0
    l1_period_s: float = L1_PERIOD_S
    l1_damping: float = L1_DAMPING
    home_heading_deg: float = 0.0
    loiter_radius_m: float = 80.0
    item_timeout_s: float | None = None
    upload_timeout_s: float | None = None
    sim_step_s: float = 0.2
    system_id: int = 1
    component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1


@dataclass
class FlownSample:
    """One recorded instant of the flight (sim time from the start command)."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    velocity_north_m_s: float
    velocity_east_m_s: float


class MockVehicle:
    """The mock: call :meth:`start` (threads) and :meth:`stop`; or use it as a context manager."""

    def __init__(
        self, connection: str, config: VehicleConfig | None = None, key: bytes | None = None
    ):
        self.config = config or VehicleConfig()
        cfg = self.config
        self._autopilot_id = (
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            if cfg.autopilot == "ardupilot"
            else mavlink.MAV_AUTOPILOT_PX4
        )
        self.link = MavlinkLink(
            connection,
            source_system=cfg.system_id,
            source_component=cfg.component_id,
            key=key,
            heartbeat=self._heartbeat(auto=False),
        )
        self.state = MissionState()
        names = ENVELOPE_PARAMETERS[cfg.autopilot]
        upload_timeout_s = (
            UPLOAD_TIMEOUT_S[cfg.autopilot]
            if cfg.upload_timeout_s is None
            else cfg.upload_timeout_s
        )
        #: The upload re-request period, its autopilot's unless configured.
        self.item_timeout_s = (
            REQUEST_TIMEOUT_S[cfg.autopilot] if cfg.item_timeout_s is None else cfg.item_timeout_s
        )
        self.server = MissionServer(
            self.link, self.state, self, cfg.autopilot, cfg.capacity, self.item_timeout_s,
            upload_timeout_s,
            {names.airspeed_min: cfg.airspeed_min_m_s, names.airspeed_max: cfg.airspeed_max_m_s,
             names.roll_limit_deg: cfg.max_bank_deg},
        )  # fmt: skip
        self.model = FixedWingModel(
            AirframeLimits(cfg.max_bank_deg, cfg.max_accel_m_s2, cfg.climb_rate_m_s),
            cfg.cruise_speed_m_s,
            (cfg.wind_north_m_s, cfg.wind_east_m_s),
            L1Guidance(cfg.l1_period_s, cfg.l1_damping),
        )
        self._clock_s = 0.0
        self.telemetry = Telemetry(
            self.link,
            self.model,
            self.state,
            self._geodetic,
            cfg.autopilot,
            cfg.time_scale,
            self.clock_s,
        )
        #: The airspeed commanded (DO_CHANGE_SPEED type 0) and the ground-speed floor (type 1).
        self._target_airspeed_m_s = cfg.cruise_speed_m_s
        self._min_groundspeed_m_s = 0.0
        self.armed = False
        #: AUTO was asked for while disarmed: the take-off starts at arming.
        self._auto_pending = False
        #: Sim time at which the mission finished (completed or joined its final loiter).
        self.finished_at_s: float | None = None
        #: What it flies after the mission: None, or ("rtl" | "loiter", centre in metres).
        self._after_mission: tuple[str, FloatArray] | None = None
        self.track: list[FlownSample] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._home: Origin | None = None  # where the flight started: its local frame's origin
        self._nav_cache: tuple[Any, FloatArray] = (None, np.zeros(2))

    # -- what the tests and the CLI read ------------------------------------------------------
    @property
    def mission(self) -> list[MissionItem]:
        """The mission it holds."""
        return self.state.mission

    @property
    def current(self) -> int:
        """The current item."""
        return self.state.current

    @property
    def reached(self) -> list[int]:
        """Items reached in this flight, in order."""
        return self.state.reached

    @property
    def complete(self) -> bool:
        """Whether the last item was reached."""
        return self.state.complete

    @property
    def events(self) -> list[str]:
        """What happened, for tests and logs."""
        return self.state.events

    # -- lifecycle -------------------------------------------------------------------------------
    def _heartbeat(self, auto: bool, armed: bool | None = None, rtl: bool = False) -> Heartbeat:
        armed = auto if armed is None else armed
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED if auto else 0
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
        ardupilot = self.config.autopilot == "ardupilot"
        custom = 0
        if rtl:
            custom = ARDUPLANE_RTL if ardupilot else PX4_AUTO_LOITER
        elif auto:
            custom = ARDUPLANE_AUTO if ardupilot else PX4_AUTO_MISSION
        return Heartbeat(
            mavlink.MAV_TYPE_FIXED_WING, self._autopilot_id, base, custom, mavlink.MAV_STATE_ACTIVE
        )

    def start(self) -> MockVehicle:
        """Start the protocol, flight and telemetry threads."""
        for target, name in (
            (self._serve, "mavlink"),
            (self._fly, "flight"),
            (lambda: self.telemetry.run(self._stop), "telemetry"),
        ):
            thread = threading.Thread(target=target, name=f"mock-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self) -> None:
        """Stop every thread and close the link."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.link.close()

    def __enter__(self) -> MockVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.link.recv(HANDLED, min(self.item_timeout_s, 0.05))
            except LinkTimeoutError:
                self.server.check_upload_timeout()
                continue
            except OSError:
                continue
            try:
                self.server.handle(msg)
            except Exception as exc:  # one bad message must not kill the vehicle
                self.events.append(f"error handling {msg.get_type()}: {exc!r}")
            self.server.check_upload_timeout()

    # -- VehicleCommands -----------------------------------------------------------------------
    def send_mission_current(self) -> None:
        """Report MISSION_CURRENT now."""
        self.telemetry.send_mission_current()

    def arm(self, armed: bool) -> bool:
        """Arm (a pending AUTO with a take-off then starts) or disarm (refused in flight)."""
        with self.state.lock:
            if not armed:
                if self.state.flying:
                    return False
                self.armed = False
                return True
            self.armed = True
            self.state.events.append("armed")
            if self._auto_pending:
                self._auto_pending = False
                return self._start_flight()
            self.link.set_heartbeat(self._heartbeat(auto=False, armed=True))
            return True

    def begin_flight(self) -> bool:
        """Start the mission (MISSION_START, mode AUTO); a take-off waits for arming."""
        with self.state.lock:
            navs = self._nav_indices()
            if not navs:
                return False
            first = self.state.mission[navs[0]]
            if first.command == mavlink.MAV_CMD_NAV_TAKEOFF and not self.armed:
                self._auto_pending = True
                self.state.events.append("AUTO: the take-off waits for arming")
                return True
            return self._start_flight()

    def _nav_indices(self) -> list[int]:
        return [
            i for i, it in enumerate(self.state.mission)
            if it.command in NAV_COMMANDS and not (self.config.autopilot == "ardupilot" and i == 0)
        ]  # fmt: skip

    def _start_flight(self) -> bool:
        """Fly from the first navigation item.

        A take-off starts from home on the ground, anything else in the air at the first item;
        that point is the local frame's origin either way.
        """
        state = self.state
        with state.lock:
            navs = self._nav_indices()
            first = state.mission[navs[0]]
            takeoff = first.command == mavlink.MAV_CMD_NAV_TAKEOFF
            if takeoff and self.config.autopilot == "ardupilot":
                at = state.mission[0]  # the home slot: where the mock stands
            else:
                at = first
            self._home = Origin(lat_deg=at.lat_deg, lon_deg=at.lon_deg, alt_m=0.0)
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
            self.track = []
            state.reached, state.reached_at_s = [], []
            state.complete = False
            state.loitering = False
            self._after_mission = None
            self.finished_at_s = None
            state.flying = True
            self.link.set_heartbeat(self._heartbeat(auto=True, armed=True))
            state.events.append(f"flight started at item {state.current}")
            return True

    # -- flight ----------------------------------------------------------------------------------
    def _nav_position(self, item: MissionItem) -> tuple[FloatArray, float]:
        assert self._home is not None
        key = (item.seq, item.x, item.y)
        if self._nav_cache[0] != key:
            n, e, _ = geodetic_to_local(self._home, item.lat_deg, item.lon_deg)
            self._nav_cache = (key, np.array([float(n), float(e)]) * 1000.0)
        return self._nav_cache[1], float(item.z)

    def run_do(self, item: MissionItem) -> None:
        """Run a DO item as the autopilot of the profile does (DO_CHANGE_SPEED only)."""
        if item.command != mavlink.MAV_CMD_DO_CHANGE_SPEED or item.param2 <= 0:
            return
        cfg = self.config
        if int(item.param1) == mavlink.SPEED_TYPE_AIRSPEED:
            self._target_airspeed_m_s = min(max(item.param2, cfg.airspeed_min_m_s),
                                            cfg.airspeed_max_m_s)  # fmt: skip
        elif int(item.param1) == mavlink.SPEED_TYPE_GROUNDSPEED and cfg.autopilot == "ardupilot":
            self._min_groundspeed_m_s = item.param2  # ArduPlane: only a floor (MIN_GROUNDSPEED)
        else:
            self.state.events.append(f"item {item.seq}: speed type {item.param1:g} ignored")
        self._update_speed_command()

    def _update_speed_command(self) -> None:
        """Set the airspeed flown: the target, raised where the ground speed is below the floor."""
        cfg = self.config
        wanted = self._target_airspeed_m_s
        shortfall = self._min_groundspeed_m_s - self.model.ground_speed_m_s
        if self._min_groundspeed_m_s > 0 and shortfall > 0:
            wanted = max(wanted, self.model.speed_m_s + shortfall)
        self.model.commanded_speed_m_s = min(max(wanted, cfg.airspeed_min_m_s),
                                             cfg.airspeed_max_m_s)  # fmt: skip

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
                    self.finished_at_s = self.model.sim_time_s
                    self._mission_complete()
                    break
                item = state.mission[state.current]
                if item.command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                    # The planned flight is over: what follows circles for ever.
                    state.loitering = True
                    self.finished_at_s = self.model.sim_time_s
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
        self.link.set_heartbeat(self._heartbeat(auto=False, armed=True, rtl=True))

    def _step(self, dt_s: float) -> None:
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

    @property
    def mission_track(self) -> list[FlownSample]:
        """The recorded track up to the mission's end (without the final loiter or RTL)."""
        end = self.finished_at_s
        return [s for s in self.track if end is None or s.t_s <= end + 1e-9]

    @property
    def finished(self) -> bool:
        """Whether the mission has done what it will: completed, or in its final loiter."""
        return self.state.complete or self.state.loitering

    def wait_finished(self, timeout_s: float) -> bool:
        """Wait until :attr:`finished` (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.finished:
                return True
            time.sleep(0.05)
        return self.finished

    def clock_s(self) -> float:
        """Return the vehicle's clock: s since boot, on its simulation's time (``time_boot_ms``).

        In flight it advances with the simulated steps, not with the wall time scaled: when the
        simulation falls behind its time scale (a loaded machine), the clock falls behind with
        it, as ArduPilot SITL's does, and stays the time the flight was flown on.
        """
        return self._clock_s

    def _fly(self) -> None:
        cfg = self.config
        next_record = 0.0
        wall_step = cfg.sim_step_s / cfg.time_scale
        wall = time.monotonic()
        while not self._stop.is_set():
            if not self.state.flying:
                self._stop.wait(0.02)
                now = time.monotonic()
                self._clock_s += (now - wall) * cfg.time_scale
                wall = now
                next_record = 0.0
                continue
            started = time.monotonic()
            self._step(cfg.sim_step_s)
            self._clock_s += cfg.sim_step_s
            wall = time.monotonic()
            if self.model.sim_time_s + 1e-9 >= next_record:
                self._record()
                next_record += 1.0
            spare = wall_step - (time.monotonic() - started)
            if spare > 0:
                self._stop.wait(spare)

    def _geodetic(self) -> tuple[float, float, float] | None:
        if self._home is None:
            return None
        position = self.model.position_m / 1000.0
        geo = local_to_geodetic(self._home, position[0], position[1])
        return float(geo.lat_deg), float(geo.lon_deg), float(self.model.alt_m)

    def _record(self) -> None:
        position = self._geodetic()
        assert position is not None
        self.track.append(FlownSample(self.model.sim_time_s, *position, *self.model.velocity_m_s))

    def track_json(self) -> dict[str, Any]:
        """Return the recorded track as a JSON-able document."""
        return {
            "autopilot": self.config.autopilot,
            "time_scale": self.config.time_scale,
            "reached": list(self.reached),
            "complete": self.complete,
            "finished": self.finished,
            "finished_at_s": self.finished_at_s,
            "samples": [sample.__dict__ for sample in self.track],
        }

    def write_track(self, path: Path) -> None:
        """Write :meth:`track_json` to ``path``."""
        path.write_text(json.dumps(self.track_json()) + "\n", encoding="utf-8")
