"""What the mock vehicle is and how it behaves: :class:`VehicleConfig`."""

from __future__ import annotations

from dataclasses import dataclass

from service.mavlink.dialect import mavlink
from service.mavlink.tracking import L1_DAMPING, L1_PERIOD_S
from sitl_mock.autopilot import Autopilot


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
