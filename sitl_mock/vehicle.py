"""A mock fixed-wing vehicle that speaks the MAVLink mission protocol and flies what it holds.

Four parts, each in its module: the protocol servers (:mod:`sitl_mock.mission_server`, over
the missions held and its autopilot's rules for them, :mod:`sitl_mock.held_mission` and
:mod:`sitl_mock.autopilot`, and :mod:`sitl_mock.command_server` for the commands and
parameters beside it), the flight model (:mod:`sitl_mock.flight`, pure kinematics), AUTO mode
(:mod:`sitl_mock.auto_mode`: the mission flown item by item, its speed items by
:mod:`sitl_mock.speed_commands`, stepped on the time scale by :mod:`sitl_mock.simulation`) and
telemetry (:mod:`sitl_mock.telemetry`); what it is, its :class:`~sitl_mock.config.VehicleConfig`.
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
import threading
import time
from pathlib import Path
from typing import Any

from service.mavlink.dialect import mavlink
from service.mavlink.envelope import ENVELOPE_PARAMETERS
from service.mavlink.items import MissionItem
from service.mavlink.link import LinkTimeoutError, MavlinkLink
from sitl_mock.auto_mode import AutoMode
from sitl_mock.autopilot import REQUEST_TIMEOUT_S, UPLOAD_TIMEOUT_S, mode_heartbeat
from sitl_mock.command_server import COMMAND_MESSAGES, CommandServer
from sitl_mock.config import VehicleConfig
from sitl_mock.flight import AirframeLimits, FixedWingModel, L1Guidance
from sitl_mock.flight_record import FlownSample
from sitl_mock.held_mission import MissionState
from sitl_mock.mission_server import HANDLED, MissionServer
from sitl_mock.simulation import SimulationLoop
from sitl_mock.telemetry import Telemetry

__all__ = ["FlownSample", "MockVehicle", "VehicleConfig"]

#: What the vehicle listens for: the mission protocol's messages, commands, parameter reads.
_HANDLED = sorted({*HANDLED, *COMMAND_MESSAGES})


class MockVehicle:
    """The mock: call :meth:`start` (threads) and :meth:`stop`; or use it as a context manager."""

    def __init__(
        self, connection: str, config: VehicleConfig | None = None, key: bytes | None = None
    ):
        self.config = config or VehicleConfig()
        cfg = self.config
        self.link = MavlinkLink(
            connection,
            source_system=cfg.system_id,
            source_component=cfg.component_id,
            key=key,
            heartbeat=mode_heartbeat(cfg.autopilot, auto=False),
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
        )  # fmt: skip
        self.commands = CommandServer(
            self.link, self, self.server,
            {names.airspeed_min: cfg.airspeed_min_m_s, names.airspeed_max: cfg.airspeed_max_m_s,
             names.roll_limit_deg: cfg.max_bank_deg},
        )  # fmt: skip
        self.model = FixedWingModel(
            AirframeLimits(cfg.max_bank_deg, cfg.max_accel_m_s2, cfg.climb_rate_m_s),
            cfg.cruise_speed_m_s,
            (cfg.wind_north_m_s, cfg.wind_east_m_s),
            L1Guidance(cfg.l1_period_s, cfg.l1_damping),
        )
        #: The mission flown: AUTO mode, with the flight's track.
        self.auto = AutoMode(cfg, self.state, self.model, self.link)
        #: The flight stepped on its time scale, and the vehicle's clock.
        self.simulation = SimulationLoop(cfg, self.state, self.auto)
        self.telemetry = Telemetry(
            self.link,
            self.model,
            self.state,
            self.auto.record.geodetic,
            cfg.autopilot,
            cfg.time_scale,
            self.simulation.clock_s,
            self.simulation.step_lock,
        )
        self.armed = False
        #: AUTO was asked for while disarmed: the take-off starts at arming.
        self._auto_pending = False
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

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

    @property
    def track(self) -> list[FlownSample]:
        """The track of this flight, one sample per simulated second."""
        return self.auto.record.samples

    @property
    def mission_track(self) -> list[FlownSample]:
        """The recorded track up to the mission's end (without the final loiter or RTL)."""
        return self.auto.record.mission_samples

    @property
    def finished_at_s(self) -> float | None:
        """Sim time at which the mission finished (completed or joined its final loiter)."""
        return self.auto.record.finished_at_s

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> MockVehicle:
        """Start the protocol, flight and telemetry threads."""
        for target, name in (
            (self._serve, "mavlink"),
            (lambda: self.simulation.run(self._stop), "flight"),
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
                msg = self.link.recv(_HANDLED, min(self.item_timeout_s, 0.05))
            except LinkTimeoutError:
                self.server.check_upload_timeout()
                continue
            except OSError:
                continue
            try:
                if msg.get_type() in COMMAND_MESSAGES:
                    self.commands.handle(msg)
                else:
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
                return self.auto.start()
            self.link.set_heartbeat(mode_heartbeat(self.config.autopilot, auto=False, armed=True))
            return True

    def begin_flight(self) -> bool:
        """Start the mission (MISSION_START, mode AUTO); a take-off waits for arming."""
        with self.state.lock:
            navs = self.auto.nav_indices()
            if not navs:
                return False
            first = self.state.mission[navs[0]]
            if first.command == mavlink.MAV_CMD_NAV_TAKEOFF and not self.armed:
                self._auto_pending = True
                self.state.events.append("AUTO: the take-off waits for arming")
                return True
            return self.auto.start()

    def run_do(self, item: MissionItem) -> None:
        """Run a DO item as the autopilot of the profile does (DO_CHANGE_SPEED only)."""
        self.auto.run_do(item)

    def track_from_here(self) -> None:
        """Track the next segment from where the aircraft is (ArduPlane after a set-current)."""
        self.auto.track_from_here()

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
        """Return the vehicle's clock: s since boot, on its simulation's time (``time_boot_ms``)."""
        return self.simulation.clock_s()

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
