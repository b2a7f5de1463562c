"""A mock fixed-wing vehicle that speaks the MAVLink mission protocol and flies what it holds.

Three parts, each in its module: the protocol server (:mod:`sitl_mock.mission_server`), the flight
model (:mod:`sitl_mock.flight`, pure kinematics) and telemetry (:mod:`sitl_mock.telemetry`).
:class:`MockVehicle` ties them to one MAVLink link and runs them in threads: on
MAV_CMD_MISSION_START (or a mode change to AUTO) it flies the mission item by item, runs its
DO_CHANGE_SPEED items on the way, reports MISSION_ITEM_REACHED, and records the flown track
(every simulated second).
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
from planner.scenario import Origin
from service.mavlink.dialect import mavlink
from service.mavlink.envelope import ENVELOPE_PARAMETERS
from service.mavlink.geodesy import geodetic_to_local, local_to_geodetic
from service.mavlink.items import MissionItem
from service.mavlink.link import Heartbeat, LinkTimeoutError, MavlinkLink
from sitl_mock.flight import AirframeLimits, FixedWingModel
from sitl_mock.mission_server import (
    ARDUPLANE_AUTO,
    HANDLED,
    PX4_AUTO_MISSION,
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
        Speed before any DO_CHANGE_SPEED.
    airspeed_min_m_s, airspeed_max_m_s
        The limits its parameters report (with the bank limit: the envelope an upload checks).
    item_timeout_s, retries
        Re-request period during an upload, and how many re-requests before giving up.
    """

    autopilot: Autopilot = "ardupilot"
    capacity: int = 724
    time_scale: float = 1.0
    max_bank_deg: float = 60.0
    cruise_speed_m_s: float = 200.0
    airspeed_min_m_s: float = 50.0
    airspeed_max_m_s: float = 300.0
    max_accel_m_s2: float = 5.0
    item_timeout_s: float = 0.25
    retries: int = 5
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
        self.server = MissionServer(
            self.link, self.state, self, cfg.autopilot, cfg.capacity, cfg.item_timeout_s,
            cfg.retries,
            {names.airspeed_min: cfg.airspeed_min_m_s, names.airspeed_max: cfg.airspeed_max_m_s,
             names.roll_limit_deg: cfg.max_bank_deg},
        )  # fmt: skip
        self.model = FixedWingModel(
            AirframeLimits(cfg.max_bank_deg, cfg.max_accel_m_s2), cfg.cruise_speed_m_s
        )
        self.telemetry = Telemetry(self.link, self.model, self.state, self._geodetic)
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
    def _heartbeat(self, auto: bool) -> Heartbeat:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED if auto else 0
        )
        custom = (
            (ARDUPLANE_AUTO if self.config.autopilot == "ardupilot" else PX4_AUTO_MISSION)
            if auto
            else 0
        )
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

    def wait_complete(self, timeout_s: float) -> bool:
        """Wait until the last item is reached (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.complete:
                return True
            time.sleep(0.05)
        return self.complete

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.link.recv(HANDLED, min(self.config.item_timeout_s, 0.05))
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

    def begin_flight(self) -> bool:
        """Start flying from the first navigation item (after home on ArduPilot)."""
        state = self.state
        with state.lock:
            navs = [
                i for i, it in enumerate(state.mission)
                if it.command == mavlink.MAV_CMD_NAV_WAYPOINT
                and not (self.config.autopilot == "ardupilot" and i == 0)
            ]  # fmt: skip
            if not navs:
                return False
            first = state.mission[navs[0]]
            self._home = Origin(lat_deg=first.lat_deg, lon_deg=first.lon_deg, alt_m=0.0)
            state.home = (first.lat_deg, first.lon_deg, 0.0)  # as ArduPilot sets home at arming
            heading = self.model.heading_rad
            following = [i for i in navs if i > navs[0]]
            if following:
                target, _ = self._nav_position(state.mission[following[0]])
                heading = math.atan2(target[1], target[0])
            self.model.reset(heading, first.z)
            for it in state.mission[: navs[0]]:
                if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
                    self.model.commanded_speed_m_s = self.model.speed_m_s = it.param2
            state.current = navs[0]
            self.track = []
            state.reached = []
            state.complete = False
            state.flying = True
            self.link.set_heartbeat(self._heartbeat(auto=True))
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

    def _advance(self) -> None:
        """Move past the current item (report it reached); run DO items on the way."""
        state = self.state
        with state.lock:
            reached = state.current
            state.reached.append(reached)
            self.link.send("mission_item_reached", reached)
            while True:
                state.current += 1
                if state.current >= len(state.mission):
                    state.current = len(state.mission) - 1
                    state.complete = True
                    state.events.append("mission complete")
                    return
                item = state.mission[state.current]
                if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                    if item.param2 > 0:
                        self.model.commanded_speed_m_s = item.param2
                    continue
                return

    def _step(self, dt_s: float) -> None:
        with self.state.lock:
            item = self.state.mission[self.state.current]
            target, alt = self._nav_position(item)
        if self.model.step(dt_s, target, alt, item.param2):
            self._advance()

    def _fly(self) -> None:
        cfg = self.config
        next_record = 0.0
        wall_step = cfg.sim_step_s / cfg.time_scale
        while not self._stop.is_set():
            if not self.state.flying or self.complete:
                self._stop.wait(0.02)
                continue
            started = time.monotonic()
            self._step(cfg.sim_step_s)
            if self.model.sim_time_s + 1e-9 >= next_record:
                self._record()
                next_record += 1.0
            if self.complete:
                self._record()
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
            "samples": [sample.__dict__ for sample in self.track],
        }

    def write_track(self, path: Path) -> None:
        """Write :meth:`track_json` to ``path``."""
        path.write_text(json.dumps(self.track_json()) + "\n", encoding="utf-8")
