"""The mock's simulation loop: the flight stepped on its time scale, and the clock it keeps.

The vehicle's clock (``time_boot_ms``) advances with the simulated steps in flight, not with the
wall time scaled: when the simulation falls behind its time scale (a loaded machine), the clock
falls behind with it, as ArduPilot SITL's does, and stays the time the flight was flown on.
"""

from __future__ import annotations

import threading
import time

from sitl_mock.auto_mode import AutoMode
from sitl_mock.config import VehicleConfig
from sitl_mock.held_mission import MissionState


class SimulationLoop:
    """Steps ``auto`` every ``config.sim_step_s`` of simulated time while the mission is flown.

    Parameters
    ----------
    config
        The step and the time scale.
    state
        Whether the mission is flown (the loop idles otherwise, its clock on the wall's).
    auto
        The mission flown: stepped, and its track recorded every simulated second.
    """

    def __init__(self, config: VehicleConfig, state: MissionState, auto: AutoMode) -> None:
        self.config, self.state, self.auto = config, state, auto
        self._clock_s = 0.0
        #: Held over a step and its clock tick, and over telemetry's reading of them: a
        #: message's state and its ``time_boot_ms`` are of the same instant.
        self.step_lock = threading.Lock()

    def clock_s(self) -> float:
        """Return the vehicle's clock: s since boot, on its simulation's time."""
        return self._clock_s

    def run(self, stop: threading.Event) -> None:
        """Step the flight until ``stop`` is set, paced to the time scale."""
        cfg = self.config
        next_record = 0.0
        wall_step = cfg.sim_step_s / cfg.time_scale
        wall = time.monotonic()
        while not stop.is_set():
            if not self.state.flying:
                stop.wait(0.02)
                now = time.monotonic()
                self._clock_s += (now - wall) * cfg.time_scale
                wall = now
                next_record = 0.0
                continue
            started = time.monotonic()
            with self.step_lock:
                self.auto.step(cfg.sim_step_s)
                self._clock_s += cfg.sim_step_s
            wall = time.monotonic()
            if self.auto.model.sim_time_s + 1e-9 >= next_record:
                self.auto.record.add_sample()
                next_record += 1.0
            spare = wall_step - (time.monotonic() - started)
            if spare > 0:
                stop.wait(spare)
