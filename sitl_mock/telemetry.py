"""What the mock tells the ground station while it lives: the messages and rates an autopilot uses.

ATTITUDE 10 Hz, GLOBAL_POSITION_INT 5 Hz, VFR_HUD 2 Hz and MISSION_CURRENT 1 Hz once it flies;
before that MISSION_CURRENT 1 Hz while it holds a mission; the wind estimate at 1 Hz throughout
(ArduPilot's WIND, PX4's WIND_COV). (HEARTBEAT at 1 Hz is the link's.) The rates and
``time_boot_ms`` run on the vehicle's clock, as on ArduPilot SITL with ``--speedup``: a mock at
time scale 40 sends 200 GLOBAL_POSITION_INT a wall second, 5 per second of its flight, and
``time_boot_ms`` is its simulation's time (the vehicle's :meth:`clock_s`).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

from service.mavlink.link import MavlinkLink
from sitl_mock.autopilot import Autopilot
from sitl_mock.flight import FixedWingModel
from sitl_mock.held_mission import MissionState

#: The fastest message's period; the others go every few ticks.
TICK_S = 0.1


class Telemetry:
    """Publishes the vehicle's state on ``link`` until :meth:`run`'s ``stop`` is set.

    Parameters
    ----------
    link
        Where to send.
    model, state
        The aircraft and its mission.
    geodetic
        (lat deg, lon deg, alt m) of the aircraft, or None before its first flight.
    autopilot, time_scale
        Whose messages, and the vehicle's simulated seconds per wall second.
    clock_s
        The vehicle's clock (s since boot); None: wall time scaled.
    step_lock
        Held by the vehicle over a simulation step and its clock's tick, and here over reading
        them, so that a message's state is the one of its ``time_boot_ms`` (read apart, 5 of
        150 GLOBAL_POSITION_INT at 40x carried the next step's position with this step's
        time: 0.2 s off, which put a 1 s turn rate up to 20 % out).
    """

    def __init__(
        self,
        link: MavlinkLink,
        model: FixedWingModel,
        state: MissionState,
        geodetic: Callable[[], tuple[float, float, float] | None],
        autopilot: Autopilot = "ardupilot",
        time_scale: float = 1.0,
        clock_s: Callable[[], float] | None = None,
        step_lock: threading.Lock | None = None,
    ) -> None:
        self.link, self.model, self.state, self.geodetic = link, model, state, geodetic
        self.autopilot, self.time_scale = autopilot, time_scale
        self._position: tuple[float, float, float] | None = None
        boot = time.monotonic()
        #: The vehicle's clock (s since boot) for ``time_boot_ms``; else wall time scaled.
        self.clock_s = clock_s or (lambda: (time.monotonic() - boot) * time_scale)
        self.step_lock = step_lock or threading.Lock()

    def send_wind(self) -> None:
        """Send the wind estimate as the autopilot does: WIND (blowing from) or WIND_COV."""
        north, east = (float(v) for v in self.model.wind_m_s)
        if self.autopilot == "ardupilot":
            from_deg = math.degrees(math.atan2(-east, -north)) % 360.0
            self.link.send("wind", from_deg, math.hypot(north, east), 0.0)
        else:
            nan = float("nan")
            self.link.send("wind_cov", 0, north, east, 0.0, 0.0, 0.0, 0.0, nan, nan)

    def send_mission_current(self) -> None:
        """MISSION_CURRENT: the current item, the mission's size and state."""
        state = self.state
        self.link.send("mission_current", state.current, len(state.mission), state.mission_state)

    def run(self, stop: threading.Event) -> None:
        """Publish every :data:`TICK_S` of the vehicle's clock until ``stop`` is set."""
        tick = 0
        while not stop.wait(TICK_S / self.time_scale):
            tick += 1
            try:
                self.publish(tick)
            except OSError:
                pass  # udpin before the peer is known

    def publish(self, tick: int) -> None:
        """Send what is due at ``tick``, each message stamped with its state's time since boot."""
        model = self.model
        with self.step_lock:
            ms = int(self.clock_s() * 1000) & 0xFFFFFFFF
            # The position is read every second tick, when it is sent (one conversion took
            # 240 us: at 40x, 400 a second were a tenth of a core); before the first flight
            # there is none.
            if tick % 2 == 0 or self._position is None:
                self._position = self.geodetic()
            position = self._position
            heading = model.heading_rad % (2 * math.pi)
            bank_rad, alt_m = model.bank_rad, model.alt_m
            vn, ve = model.velocity_m_s
            speed_m_s, ground_speed_m_s = model.speed_m_s, model.ground_speed_m_s
        if tick % 10 == 0:
            self.send_wind()
        if position is None:
            if tick % 10 == 0 and self.state.mission:
                self.send_mission_current()
            return
        self.link.send("attitude", ms, bank_rad, 0.0, heading, 0.0, 0.0, 0.0)
        if tick % 2 == 0:
            lat, lon, alt = position
            self.link.send(
                "global_position_int", ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                int(alt * 1000), int(vn * 100), int(ve * 100), 0,
                int(math.degrees(heading) * 100) % 36000,
            )  # fmt: skip
        if tick % 5 == 0:
            self.link.send(
                "vfr_hud", speed_m_s, ground_speed_m_s, int(math.degrees(heading)) % 360, 50,
                alt_m, 0.0,
            )  # fmt: skip
        if tick % 10 == 0:
            self.send_mission_current()
