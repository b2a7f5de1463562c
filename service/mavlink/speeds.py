"""The speed a mission commands, per autopilot, so that the planned ground speeds are flown.

A plan's speeds are ground speeds: the time spent in each zone, and so the exposure, depends on
them. Neither fixed-wing autopilot tracks a commanded ground speed:

- ArduPlane: DO_CHANGE_SPEED with speed type 1 (ground speed) only sets MIN_GROUNDSPEED, a
  floor; the plane keeps AIRSPEED_CRUISE when that is faster (on SITL a 17.5 m/s plan flew at
  22 m/s and arrived 22 % early). Speed type 0 sets the target airspeed, and is flown.
- PX4: the fixed-wing position controller takes DO_CHANGE_SPEED only with speed type 0 (its
  param2 is the equivalent airspeed setpoint); a ground speed there is ignored.

So each segment commands the airspeed that gives the planned ground speed along the segment's
track in the wind the vehicle reports (ArduPilot's WIND, PX4's WIND_COV), or in still air when
it reports none: a = |v_g u - w| for ground speed v_g along unit track u and wind velocity w.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from service.mavlink.dialect import mavlink
from service.mavlink.items import Profile
from service.mavlink.link import LinkTimeoutError, MavlinkLink

SPEED_TYPE_AIRSPEED = float(mavlink.SPEED_TYPE_AIRSPEED)

#: Why each profile commands airspeed (said in the mission's summary).
WHY_AIRSPEED: dict[Profile, str] = {
    "ardupilot": (
        "ArduPlane flies DO_CHANGE_SPEED type 0 (airspeed) as its target airspeed; type 1 "
        "(ground speed) would only set the MIN_GROUNDSPEED floor"
    ),
    "px4": (
        "PX4's fixed-wing controller takes DO_CHANGE_SPEED type 0 (airspeed) as its airspeed "
        "setpoint and ignores a ground speed"
    ),
}


@dataclass(frozen=True)
class Wind:
    """Wind velocity (where the air moves to), north and east, in m/s."""

    north_m_s: float = 0.0
    east_m_s: float = 0.0
    #: Where the estimate came from ("still air" when the vehicle reported none).
    source: str = "still air"

    @classmethod
    def from_direction(cls, from_deg: float, speed_m_s: float, source: str) -> Wind:
        """Wind given as the direction it blows *from* (ArduPilot's WIND) and its speed."""
        to_rad = math.radians(from_deg + 180.0)
        return cls(speed_m_s * math.cos(to_rad), speed_m_s * math.sin(to_rad), source)

    @property
    def speed_m_s(self) -> float:
        """Wind speed."""
        return math.hypot(self.north_m_s, self.east_m_s)

    def __str__(self) -> str:
        if self.speed_m_s < 0.05:
            return f"no wind ({self.source})"
        from_deg = math.degrees(math.atan2(-self.east_m_s, -self.north_m_s)) % 360.0
        return f"wind {self.speed_m_s:.1f} m/s from {from_deg:.0f} deg ({self.source})"


STILL_AIR = Wind()


def airspeed_for(ground_speed_m_s: float, track_rad: float, wind: Wind) -> float:
    """Return the airspeed that makes good ``ground_speed_m_s`` along ``track_rad`` in ``wind``."""
    north = ground_speed_m_s * math.cos(track_rad) - wind.north_m_s
    east = ground_speed_m_s * math.sin(track_rad) - wind.east_m_s
    return math.hypot(north, east)


@dataclass(frozen=True)
class SpeedCommand:
    """One DO_CHANGE_SPEED: the item, what it commands and what it is meant to give."""

    seq: int
    airspeed_m_s: float
    ground_speed_m_s: float
    track_deg: float

    def describe(self, wind: Wind) -> str:
        """One line for the summary."""
        return (
            f"item {self.seq}: airspeed {self.airspeed_m_s:.1f} m/s for the planned ground speed "
            f"{self.ground_speed_m_s:.1f} m/s on track {self.track_deg:.0f} deg, {wind}"
        )


def read_wind(link: MavlinkLink, profile: Profile, timeout_s: float = 2.0) -> Wind:
    """Return the wind the vehicle on ``link`` estimates, or still air if it reports none.

    ArduPilot streams WIND (direction the wind comes from, speed); PX4 streams WIND_COV (wind
    velocity north and east). Only the message of ``profile`` is awaited.
    """
    name = "WIND" if profile == "ardupilot" else "WIND_COV"
    try:
        msg = link.recv([name], timeout_s)
    except LinkTimeoutError:
        return STILL_AIR
    if name == "WIND":
        return Wind.from_direction(float(msg.direction), float(msg.speed), "the vehicle's WIND")
    if math.isnan(msg.wind_x) or math.isnan(msg.wind_y):
        return STILL_AIR
    return Wind(float(msg.wind_x), float(msg.wind_y), "the vehicle's WIND_COV")
