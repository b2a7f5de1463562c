"""The mock's flight model: point-mass fixed-wing kinematics, pure (no sockets, no threads).

Commanded ground speed with an acceleration limit, a turn-rate limit from the bank-angle limit
(omega = g tan(phi) / v), L1-style tracking of the straight segment between waypoints, and a
waypoint counted reached inside its acceptance radius or once the segment's end is passed.
Positions are metres north/east of the flight's start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.arrays import FloatArray
from service.mavlink.envelope import GRAVITY_M_S2


@dataclass(frozen=True)
class AirframeLimits:
    """What the airframe can do."""

    max_bank_deg: float = 60.0
    max_accel_m_s2: float = 5.0

    def max_turn_rate_rad_s(self, speed_m_s: float) -> float:
        """Coordinated-turn rate at the bank limit: g tan(phi) / v."""
        return GRAVITY_M_S2 * math.tan(math.radians(self.max_bank_deg)) / max(speed_m_s, 1.0)


class FixedWingModel:
    """One aircraft's state and how it moves toward the current waypoint.

    Parameters
    ----------
    limits
        Bank and acceleration limits.
    speed_m_s
        Initial (and commanded) ground speed.
    """

    def __init__(self, limits: AirframeLimits, speed_m_s: float) -> None:
        self.limits = limits
        self.position_m: FloatArray = np.zeros(2)
        self.alt_m = 0.0
        self.heading_rad = 0.0
        self.speed_m_s = speed_m_s
        self.commanded_speed_m_s = speed_m_s
        self.bank_rad = 0.0
        self.sim_time_s = 0.0
        #: Start of the segment being tracked (None: the position when the next step starts).
        self.segment_start_m: FloatArray | None = None

    def reset(self, heading_rad: float, alt_m: float) -> None:
        """Put the aircraft at the origin, heading ``heading_rad``, clock at 0."""
        self.position_m = np.zeros(2)
        self.heading_rad, self.alt_m = heading_rad, alt_m
        self.sim_time_s, self.segment_start_m = 0.0, None

    @property
    def velocity_m_s(self) -> tuple[float, float]:
        """(north, east) velocity."""
        return (
            self.speed_m_s * math.cos(self.heading_rad),
            self.speed_m_s * math.sin(self.heading_rad),
        )

    def step(self, dt_s: float, target_m: FloatArray, alt_m: float, acceptance_m: float) -> bool:
        """Fly ``dt_s`` toward ``target_m``; return True when the waypoint is reached."""
        if self.segment_start_m is None:
            self.segment_start_m = self.position_m.copy()
        start = self.segment_start_m
        # L1-style guidance: aim at a point a lookahead distance ahead along the segment.
        lookahead = max(4.0 * self.speed_m_s, 300.0)
        segment = target_m - start
        segment_m = float(np.hypot(*segment))
        distance_m = float(np.hypot(*(target_m - self.position_m)))
        if segment_m > 1e-6:
            u = segment / segment_m
            along = float(np.dot(self.position_m - start, u))
            aim = start + u * min(max(along, 0.0) + lookahead, segment_m)
            if along + lookahead >= segment_m:
                aim = target_m
        else:
            along, aim = 0.0, target_m
        desired = math.atan2(aim[1] - self.position_m[1], aim[0] - self.position_m[0])
        error = math.atan2(
            math.sin(desired - self.heading_rad), math.cos(desired - self.heading_rad)
        )
        max_rate = self.limits.max_turn_rate_rad_s(self.speed_m_s)
        rate = max(-max_rate, min(max_rate, error / max(dt_s, 1e-3) * 0.5))
        self.bank_rad = math.atan(rate * self.speed_m_s / GRAVITY_M_S2)
        self.heading_rad += rate * dt_s
        dv = self.commanded_speed_m_s - self.speed_m_s
        limit = self.limits.max_accel_m_s2 * dt_s
        self.speed_m_s += max(-limit, min(limit, dv))
        self.position_m = self.position_m + self.speed_m_s * dt_s * np.array(
            [math.cos(self.heading_rad), math.sin(self.heading_rad)]
        )
        self.alt_m = alt_m
        self.sim_time_s += dt_s
        passed = segment_m > 1e-6 and along >= segment_m
        if distance_m <= max(acceptance_m, self.speed_m_s * dt_s) or passed:
            self.segment_start_m = target_m
            return True
        return False
