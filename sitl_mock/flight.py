"""The mock's flight model: point-mass fixed-wing kinematics, pure (no sockets, no threads).

Commanded airspeed with an acceleration limit, a turn-rate limit from the bank-angle limit
(omega = g tan(phi) / v), a steady wind the aircraft crabs into, L1 tracking of the straight
segment between waypoints (ArduPilot's ``AP_L1_Control``: a lateral acceleration of
4 zeta^2 v^2 sin(eta) / L1 toward a point L1 = zeta T v / pi ahead on the segment, so the turn
onto a new segment builds up over seconds instead of snapping at the bank limit), and a waypoint
counted reached inside its acceptance radius or once the segment's end is passed (as ArduPlane
does). A take-off runs along the heading and climbs at
the climb-rate limit; a loiter circles its centre clockwise. Positions are metres north/east of
the flight's start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.arrays import FloatArray
from service.mavlink.envelope import GRAVITY_M_S2
from service.mavlink.tracking import L1_DAMPING, L1_PERIOD_S, l1_distance_m, l1_turn_rate_rad_s


@dataclass(frozen=True)
class AirframeLimits:
    """What the airframe can do."""

    max_bank_deg: float = 60.0
    max_accel_m_s2: float = 5.0
    climb_rate_m_s: float = 5.0

    def max_turn_rate_rad_s(self, speed_m_s: float) -> float:
        """Coordinated-turn rate at the bank limit: g tan(phi) / v."""
        return GRAVITY_M_S2 * math.tan(math.radians(self.max_bank_deg)) / max(speed_m_s, 1.0)


@dataclass(frozen=True)
class L1Guidance:
    """The L1 waypoint-tracking law (:mod:`service.mavlink.tracking`).

    Attributes
    ----------
    period_s, damping
        ``NAVL1_PERIOD`` and ``NAVL1_DAMPING`` (ArduPlane's defaults).
    min_distance_m
        The shortest L1 distance (slow flight still looks this far ahead).
    """

    period_s: float = L1_PERIOD_S
    damping: float = L1_DAMPING
    min_distance_m: float = 50.0

    def distance_m(self, ground_speed_m_s: float) -> float:
        """Return the L1 distance at ``ground_speed_m_s``, at least ``min_distance_m``."""
        return max(
            l1_distance_m(ground_speed_m_s, self.period_s, self.damping), self.min_distance_m
        )

    def turn_rate_rad_s(self, ground_speed_m_s: float, eta_rad: float) -> float:
        """Return the L1 law's turn rate ``eta_rad`` off the line to the L1 point."""
        return l1_turn_rate_rad_s(
            ground_speed_m_s, eta_rad, self.distance_m(ground_speed_m_s), self.damping
        )


class FixedWingModel:
    """One aircraft's state and how it moves toward the current waypoint.

    Parameters
    ----------
    limits
        Bank and acceleration limits.
    speed_m_s
        Initial (and commanded) airspeed.
    wind_m_s
        Wind velocity (north, east) the air moves with.
    guidance
        How it tracks a segment between waypoints (ArduPlane's L1 defaults when None).
    """

    def __init__(
        self,
        limits: AirframeLimits,
        speed_m_s: float,
        wind_m_s: tuple[float, float] = (0.0, 0.0),
        guidance: L1Guidance | None = None,
    ) -> None:
        self.limits = limits
        self.guidance = guidance or L1Guidance()
        self.position_m: FloatArray = np.zeros(2)
        self.alt_m = 0.0
        self.heading_rad = 0.0
        self.speed_m_s = speed_m_s
        self.commanded_speed_m_s = speed_m_s
        self.wind_m_s: FloatArray = np.asarray(wind_m_s, dtype=float)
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
        """(north, east) ground velocity: the air's velocity plus the wind."""
        return (
            self.speed_m_s * math.cos(self.heading_rad) + float(self.wind_m_s[0]),
            self.speed_m_s * math.sin(self.heading_rad) + float(self.wind_m_s[1]),
        )

    @property
    def ground_speed_m_s(self) -> float:
        """Speed over the ground."""
        return math.hypot(*self.velocity_m_s)

    def _heading_for_track(self, track_rad: float) -> float:
        """Return the heading whose air velocity plus the wind lies along ``track_rad`` (crab)."""
        right = np.array([-math.sin(track_rad), math.cos(track_rad)])
        cross = float(np.dot(self.wind_m_s, right)) / max(self.speed_m_s, 1.0)
        return track_rad - math.asin(max(-1.0, min(1.0, cross)))

    def _heading_error_rad(self, track_rad: float) -> float:
        """Angle from the heading to the one that flies along ``track_rad`` (wrapped)."""
        desired = self._heading_for_track(track_rad)
        return math.atan2(
            math.sin(desired - self.heading_rad), math.cos(desired - self.heading_rad)
        )

    def _turn(self, dt_s: float, rate_rad_s: float) -> None:
        """Turn at ``rate_rad_s``, or at the bank limit's rate where that is slower."""
        max_rate = self.limits.max_turn_rate_rad_s(self.speed_m_s)
        rate = max(-max_rate, min(max_rate, rate_rad_s))
        self.bank_rad = math.atan(rate * self.speed_m_s / GRAVITY_M_S2)
        self.heading_rad += rate * dt_s

    def _turn_toward(self, dt_s: float, track_rad: float) -> None:
        """Take out half the heading error per step (the loiter's capture of its circle)."""
        self._turn(dt_s, self._heading_error_rad(track_rad) / max(dt_s, 1e-3) * 0.5)

    def _move(self, dt_s: float, alt_m: float) -> None:
        dv = self.commanded_speed_m_s - self.speed_m_s
        limit = self.limits.max_accel_m_s2 * dt_s
        self.speed_m_s += max(-limit, min(limit, dv))
        self.position_m = self.position_m + dt_s * np.array(self.velocity_m_s)
        climb = self.limits.climb_rate_m_s * dt_s
        self.alt_m += max(-climb, min(climb, alt_m - self.alt_m))
        self.sim_time_s += dt_s

    def takeoff_step(self, dt_s: float, alt_m: float, rotate_m_s: float) -> bool:
        """Roll and climb along the heading; return True once within 1 m of ``alt_m``.

        The aircraft accelerates on the ground until ``rotate_m_s`` and climbs after that.
        """
        self.bank_rad = 0.0
        self._move(dt_s, alt_m if self.speed_m_s >= rotate_m_s else self.alt_m)
        if abs(self.alt_m - alt_m) <= 1.0:
            self.segment_start_m = self.position_m.copy()
            return True
        return False

    def loiter_step(self, dt_s: float, centre_m: FloatArray, radius_m: float, alt_m: float) -> bool:
        """Fly ``dt_s`` on the clockwise circle about ``centre_m``; True once on the circle."""
        offset = self.position_m - centre_m
        distance = float(np.hypot(*offset))
        if distance < 1e-6:
            offset, distance = np.array([1.0, 0.0]), 1.0
        bearing = math.atan2(offset[1], offset[0])  # clockwise = increasing bearing (N to E)
        # Aim a little ahead on the circle: far out this points at the circle, on it along it.
        lead = min(1.0, max(0.15, 2.0 * self.speed_m_s / max(radius_m, 1.0)))
        aim = centre_m + radius_m * np.array([math.cos(bearing + lead), math.sin(bearing + lead)])
        self._turn_toward(
            dt_s, math.atan2(aim[1] - self.position_m[1], aim[0] - self.position_m[0])
        )
        self._move(dt_s, alt_m)
        return abs(distance - radius_m) <= max(0.1 * radius_m, 20.0)

    def step(self, dt_s: float, target_m: FloatArray, alt_m: float, acceptance_m: float) -> bool:
        """Fly ``dt_s`` toward ``target_m``; return True when the waypoint is reached."""
        start = self.segment_start_m  # read once: a set-current may clear it meanwhile
        if start is None:
            start = self.segment_start_m = self.position_m.copy()
        # L1 guidance: aim at the point L1 ahead along the segment and turn toward it with
        # the L1 law's lateral acceleration (4 v at ArduPlane's defaults).
        lookahead = self.guidance.distance_m(self.ground_speed_m_s)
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
        eta = self._heading_error_rad(
            math.atan2(aim[1] - self.position_m[1], aim[0] - self.position_m[0])
        )
        self._turn(dt_s, self.guidance.turn_rate_rad_s(self.ground_speed_m_s, eta))
        self._move(dt_s, alt_m)
        passed = segment_m > 1e-6 and along >= segment_m
        if distance_m <= max(acceptance_m, self.ground_speed_m_s * dt_s) or passed:
            self.segment_start_m = target_m
            return True
        return False
