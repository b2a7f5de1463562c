"""The mock's DO_CHANGE_SPEED (sitl_mock.speed_commands) against the autopilots' rules, by hand.

ArduPlane: type 0 (airspeed) is the target, held within AIRSPEED_MIN..MAX; type 1 (ground speed)
is only the MIN_GROUNDSPEED floor, which raises the airspeed by the shortfall. PX4 ignores type 1.
"""

from __future__ import annotations

import pytest

from service.mavlink.dialect import mavlink
from service.mavlink.items import MissionItem
from sitl_mock.config import VehicleConfig
from sitl_mock.speed_commands import SpeedCommands


def _change_speed(speed_type: int, speed_m_s: float, seq: int = 3) -> MissionItem:
    return MissionItem(
        seq, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1,
        float(speed_type), speed_m_s, -1.0, 0.0, 0, 0, 0.0,
    )  # fmt: skip


def test_an_airspeed_item_sets_the_target_within_the_airspeed_limits() -> None:
    speeds = SpeedCommands(VehicleConfig(airspeed_min_m_s=50.0, airspeed_max_m_s=300.0))
    assert speeds.airspeed_m_s(200.0, 200.0) == 200.0  # the cruise speed before any item
    assert speeds.run(_change_speed(mavlink.SPEED_TYPE_AIRSPEED, 240.0)) is None
    assert speeds.airspeed_m_s(200.0, 200.0) == 240.0
    speeds.run(_change_speed(mavlink.SPEED_TYPE_AIRSPEED, 400.0))
    assert speeds.airspeed_m_s(200.0, 200.0) == 300.0  # AIRSPEED_MAX
    speeds.run(_change_speed(mavlink.SPEED_TYPE_AIRSPEED, 10.0))
    assert speeds.airspeed_m_s(200.0, 200.0) == 50.0  # AIRSPEED_MIN
    speeds.run(_change_speed(mavlink.SPEED_TYPE_AIRSPEED, -1.0))  # "no change" keeps it
    assert speeds.target_airspeed_m_s == 50.0


def test_ardupilot_takes_a_ground_speed_item_as_a_floor_only() -> None:
    speeds = SpeedCommands(VehicleConfig(autopilot="ardupilot", cruise_speed_m_s=200.0))
    assert speeds.run(_change_speed(mavlink.SPEED_TYPE_GROUNDSPEED, 220.0)) is None
    assert speeds.target_airspeed_m_s == 200.0  # the airspeed target is not changed
    # 210 m/s over the ground: 10 short of the floor, so 10 more airspeed.
    assert speeds.airspeed_m_s(200.0, 210.0) == pytest.approx(210.0)  # 200 + (220 - 210)
    # A 30 m/s headwind: 200 m/s airspeed is 170 over the ground, 50 short.
    assert speeds.airspeed_m_s(200.0, 170.0) == pytest.approx(250.0)
    # Over the floor: the target.
    assert speeds.airspeed_m_s(200.0, 230.0) == 200.0
    # The raise is held within AIRSPEED_MAX (300): 280 + (220 - 100) = 400.
    assert speeds.airspeed_m_s(280.0, 100.0) == 300.0


def test_px4_ignores_a_ground_speed_item_and_says_so() -> None:
    speeds = SpeedCommands(VehicleConfig(autopilot="px4", cruise_speed_m_s=200.0))
    said = speeds.run(_change_speed(mavlink.SPEED_TYPE_GROUNDSPEED, 220.0, seq=7))
    assert said == "item 7: speed type 1 ignored"
    assert speeds.min_groundspeed_m_s == 0.0
    assert speeds.airspeed_m_s(200.0, 150.0) == 200.0  # no floor to raise it


def test_items_that_are_not_speed_changes_change_nothing() -> None:
    speeds = SpeedCommands(VehicleConfig())
    waypoint = MissionItem(
        4, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
        0.0, 240.0, 0.0, 0.0, 350000000, -1170000000, 100.0,
    )  # fmt: skip
    assert speeds.run(waypoint) is None
    assert (speeds.target_airspeed_m_s, speeds.min_groundspeed_m_s) == (200.0, 0.0)
