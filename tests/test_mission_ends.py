"""How a mission starts and ends, what speed it commands, and the fence and rally it carries."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from planner.ends import clear_loiter_point, flown_route
from planner.geodesy import geodetic_to_local
from planner.mission import MissionPlan
from planner.scenario import Scenario, load_scenario
from service.mavlink.conversion import ConversionOptions, convert_plan
from service.mavlink.geofence import (
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_RALLY,
)
from service.mavlink.items import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
)
from service.mavlink.speeds import Wind, airspeed_for


def test_the_loiter_moves_clear_of_every_zone_only_when_it_must() -> None:
    fig9 = load_scenario("fig9")
    radius = fig9.loiter_radius_km
    t3 = fig9.route[-1]  # 30 km from R3 (radius 40): its loiter would sit inside the zone
    north, east = clear_loiter_point(fig9, t3, radius)
    for radar in fig9.radars:
        clearance = math.hypot(north - radar.north_km, east - radar.east_km)
        assert clearance >= radar.engagement_radius_km + radius
    # The nearest such point: 40 + 10 km from R3 at (200, -100), straight out from T3.
    assert math.hypot(north - 200.0, east + 100.0) == pytest.approx(50.0, abs=0.05)
    assert math.hypot(north - t3.north_km, east - t3.east_km) == pytest.approx(20.0, abs=0.1)
    fig7 = load_scenario("fig7")  # its target is 70 km from R2: the loiter stays there
    assert flown_route(fig7) == list(fig7.route)


def test_return_plans_a_leg_home_and_loiters_there() -> None:
    document: dict[str, Any] = load_scenario("fig7").model_dump()
    document["ends"] = {"finish": "return"}
    route = flown_route(Scenario.model_validate(document))
    assert len(route) == 3 and (route[-1].north_km, route[-1].east_km) == (-50.0, -50.0)
    with pytest.raises(ValueError, match="finish"):
        Scenario.model_validate({**document, "ends": {"finish": "rtl"}})


def test_airspeed_makes_good_the_planned_ground_speed_in_the_wind() -> None:
    wind = Wind.from_direction(270.0, 10.0, "test")  # from the west: blows toward the east
    assert (wind.north_m_s, wind.east_m_s) == pytest.approx((0.0, 10.0), abs=1e-12)
    # Downwind (track east), 30 m/s over the ground needs 20 m/s through the air; upwind 40.
    assert airspeed_for(30.0, math.pi / 2, wind) == pytest.approx(20.0)
    assert airspeed_for(30.0, -math.pi / 2, wind) == pytest.approx(40.0)
    # Crosswind (track north): the air velocity (30 north, -10 east) has |a| = sqrt(1000).
    assert airspeed_for(30.0, 0.0, wind) == pytest.approx(math.sqrt(1000.0))


def test_the_mission_commands_wind_corrected_airspeeds(fig7_plan: MissionPlan) -> None:
    wind = Wind(5.0, -5.0, "test")
    conversion = convert_plan(fig7_plan, ConversionOptions(wind=wind))
    waypoints = conversion.waypoints
    for command in conversion.speed_commands:
        item = conversion.items[command.seq]
        assert item.command == MAV_CMD_DO_CHANGE_SPEED and item.param1 == 0.0
        # The segment flown once the item runs: autopilots run a DO item when the NAV item
        # before it is reached (ArduPlane SITL: "Reached waypoint #20", "Mission: 21
        # ChangeSpeed", "Mission: 22 WP"), so from that waypoint to the next one. Its ground
        # velocity minus the wind, recomputed from the waypoints.
        nav_before = sum(
            1
            for it in conversion.items[: command.seq]
            if it.command == MAV_CMD_NAV_WAYPOINT and it.seq > 0
        )
        a, b = waypoints[nav_before - 1], waypoints[nav_before]
        length_m = 1000 * math.dist((a.north_km, a.east_km), (b.north_km, b.east_km))
        ground = length_m / (b.t_s - a.t_s)
        u = np.array([b.north_km - a.north_km, b.east_km - a.east_km]) * 1000 / length_m
        expected = float(np.hypot(*(ground * u - [5.0, -5.0])))
        assert item.param2 == pytest.approx(expected, abs=0.01)
    notes = conversion.speed_notes()
    assert "(ground speed) would only set the MIN_GROUNDSPEED floor" in notes[0]
    assert "wind 7.1 m/s from 135 deg (test)" in notes[1]


def test_a_take_off_comes_first_and_the_fence_covers_the_avoided_zones(
    fig7_plan: MissionPlan,
) -> None:
    document = fig7_plan.to_document()
    takeoff = document.scenario.model_copy(
        update={"ends": document.scenario.ends.model_copy(update={"takeoff": True})}
    )
    conversion = convert_plan(document.model_copy(update={"scenario": takeoff}))
    first = conversion.items[1]
    assert first.command == MAV_CMD_NAV_TAKEOFF and first.z == 12_000.0 and first.param1 == 15.0
    fence = conversion.geofence
    assert fence is not None and fence.fenced == ["R1", "R2"] and fence.entered == []
    for item, radar in zip(fence.fence_items, document.scenario.radars, strict=True):
        assert item.command == MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
        assert item.mission_type == MAV_MISSION_TYPE_FENCE and item.param1 == 40_000.0
        north, east, _ = geodetic_to_local(document.scenario.origin, item.lat_deg, item.lon_deg)
        assert (float(north), float(east)) == pytest.approx((radar.north_km, radar.east_km),
                                                            abs=1e-4)  # fmt: skip
    (rally,) = fence.rally_items
    assert rally.command == MAV_CMD_NAV_RALLY_POINT and rally.mission_type == MAV_MISSION_TYPE_RALLY
    north, east, _ = geodetic_to_local(document.scenario.origin, rally.lat_deg, rally.lon_deg)
    # At the plan's last point: within the leg's final radius (0.5 km) of the target.
    assert math.hypot(float(north) - 150.0, float(east) - 150.0) <= 0.5


def test_a_zone_the_plan_enters_gets_no_fence(fig9_plan: MissionPlan) -> None:
    fence = convert_plan(fig9_plan).geofence
    assert fence is not None
    assert fence.fenced == [] and sorted(fence.entered) == ["R1", "R2", "R3"]
