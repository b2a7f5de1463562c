"""DO_CHANGE_SPEED as the mock's autopilot runs it: an airspeed target and a ground-speed floor.

ArduPlane (seen on SITL, README there): speed type 0 sets the target airspeed, held within
AIRSPEED_MIN..MAX; type 1 sets only a floor on the ground speed (MIN_GROUNDSPEED), which raises
the airspeed flown where a headwind holds the ground speed under it. PX4 takes type 0 and
ignores type 1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from service.mavlink.dialect import mavlink
from service.mavlink.items import MissionItem
from sitl_mock.config import VehicleConfig


@dataclass
class SpeedCommands:
    """The speeds commanded so far in a flight (the cruise speed until a DO_CHANGE_SPEED)."""

    config: VehicleConfig
    #: The airspeed commanded (DO_CHANGE_SPEED type 0; the cruise speed before any).
    target_airspeed_m_s: float = field(init=False)
    #: The ground-speed floor (type 1, ArduPilot only; 0: none).
    min_groundspeed_m_s: float = 0.0

    def __post_init__(self) -> None:
        self.target_airspeed_m_s = self.config.cruise_speed_m_s

    def run(self, item: MissionItem) -> str | None:
        """Take a DO_CHANGE_SPEED item; return what was ignored, or None (other items: no-op)."""
        if item.command != mavlink.MAV_CMD_DO_CHANGE_SPEED or item.param2 <= 0:
            return None
        cfg = self.config
        if int(item.param1) == mavlink.SPEED_TYPE_AIRSPEED:
            self.target_airspeed_m_s = min(max(item.param2, cfg.airspeed_min_m_s),
                                           cfg.airspeed_max_m_s)  # fmt: skip
        elif int(item.param1) == mavlink.SPEED_TYPE_GROUNDSPEED and cfg.autopilot == "ardupilot":
            self.min_groundspeed_m_s = item.param2  # ArduPlane: only a floor (MIN_GROUNDSPEED)
        else:
            return f"item {item.seq}: speed type {item.param1:g} ignored"
        return None

    def airspeed_m_s(self, airspeed_m_s: float, ground_speed_m_s: float) -> float:
        """Return the airspeed to fly: the target, raised where the ground speed is under the floor.

        ``airspeed_m_s`` and ``ground_speed_m_s`` are the aircraft's now.
        """
        cfg = self.config
        wanted = self.target_airspeed_m_s
        shortfall = self.min_groundspeed_m_s - ground_speed_m_s
        if self.min_groundspeed_m_s > 0 and shortfall > 0:
            wanted = max(wanted, airspeed_m_s + shortfall)
        return min(max(wanted, cfg.airspeed_min_m_s), cfg.airspeed_max_m_s)
