"""A mission changed while it is flown: what each autopilot does, and the mock doing the same.

Observed on ArduPlane SITL (``../shared/ardupilot-sitl``, 2026-12-17; the same steps run in
``test_arduplane_sitl.py``): uploaded during AUTO while flying to item 22, with every waypoint
from 22 on moved 400 m east, the plane kept its index and flew on to the *old* item 22 (to
within 37 m of it; "Reached waypoint #22"), then item 24 of the new mission. With
MISSION_SET_CURRENT 22 sent after the upload it said "Mission: 22 WP" and flew to the new item
22 (to within 48 m). PX4 (mavlink_mission.cpp, mission_base.cpp) takes the new current item from
the item uploaded with ``current`` set, else keeps its index, and flies the new item at once.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace

import pytest

from planner.mission import MissionPlan
from service.mavlink.conversion import ConversionOptions, convert_plan
from service.mavlink.items import MAV_CMD_NAV_WAYPOINT, MissionItem, Profile
from service.mavlink.link import MavlinkLink
from service.mavlink.protocol import MissionClient
from service.mavlink.upload import UploadRequest, upload_plan
from sitl_mock.vehicle import FlownSample, MockVehicle, VehicleConfig
from tests.conftest import free_udp_port

#: How far the waypoints ahead are moved (east), and how near "flew to it" must come (fig7's
#: aircraft turns on 5 km: it passes a waypoint it cannot turn onto, as ArduPlane does, by
#: crossing the line through it at right angles to its track).
MOVE_M, NEAR_M = 2000.0, 500.0


def _wait(condition: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return False


def _moved_east(items: list[MissionItem], first: int) -> list[MissionItem]:
    """The mission with every NAV_WAYPOINT from seq ``first`` on moved ``MOVE_M`` east."""
    out = []
    for item in items:
        if item.seq >= first and item.command == MAV_CMD_NAV_WAYPOINT:
            lat = math.radians(item.lat_deg)
            item = replace(item, y=item.y + round(MOVE_M / (111_320 * math.cos(lat)) * 1e7))
        out.append(item)
    return out


def _distance_m(sample: FlownSample, item: MissionItem) -> float:
    north = (sample.lat_deg - item.lat_deg) * 111_320
    east = (sample.lon_deg - item.lon_deg) * 111_320 * math.cos(math.radians(item.lat_deg))
    return math.hypot(north, east)


def _closest_m(vehicle: MockVehicle, item: MissionItem, until: Callable[[], bool]) -> float:
    """The flown track's closest approach to ``item`` from now until ``until()`` (or 20 s)."""
    first = len(vehicle.track)
    _wait(until, 20.0)
    return min(_distance_m(sample, item) for sample in vehicle.track[first:])


def _fly_to_middle(
    fig7_plan: MissionPlan, profile: Profile
) -> tuple[MockVehicle, str, list[MissionItem], int]:
    port = free_udp_port()
    connection = f"udpout:127.0.0.1:{port}"
    vehicle = MockVehicle(
        f"udpin:127.0.0.1:{port}", VehicleConfig(autopilot=profile, time_scale=50.0)
    ).start()
    items = convert_plan(fig7_plan, ConversionOptions(profile)).items
    upload_plan(fig7_plan.to_document(), UploadRequest(connection, profile=profile, start=True))
    navs = [it.seq for it in items if it.command == MAV_CMD_NAV_WAYPOINT and it.seq > 0]
    middle = navs[len(navs) // 2]
    assert _wait(lambda: vehicle.current == middle, 60), vehicle.current
    return vehicle, connection, items, middle


@pytest.mark.parametrize("set_current", [False, True])
def test_ardupilot_flies_on_to_the_old_item_unless_the_current_item_is_set(
    fig7_plan: MissionPlan, set_current: bool
) -> None:
    vehicle, connection, items, middle = _fly_to_middle(fig7_plan, "ardupilot")
    try:
        moved = _moved_east(items, middle)
        with MavlinkLink(connection) as link:
            link.wait_heartbeat(5.0)
            client = MissionClient(link)
            client.upload(moved)
            assert vehicle.current == middle  # the index is kept, not reset to the first item
            if set_current:
                model = vehicle.model
                old_start, here = model.segment_start_m, model.position_m.copy()
                assert old_start is not None
                client.set_current(middle)
                # ArduPlane tracks from where it is then (set-current clears next_wp_crosstrack,
                # so set_next_WP takes prev_WP_loc = current_loc), not from the last waypoint.
                assert _wait(
                    lambda: (
                        model.segment_start_m is not None and model.segment_start_m is not old_start
                    ),
                    5.0,
                )
                new_start, now = model.segment_start_m, model.position_m.copy()
                assert new_start is not None
                # Set before the item was reached (a reached waypoint also starts a segment),
                # and on the path flown since the set-current was sent.
                assert vehicle.current == middle, vehicle.current
                assert math.dist(new_start, here) <= math.dist(now, here) + 1.0, (
                    new_start, here, now
                )  # fmt: skip

        def passed() -> bool:
            return vehicle.current > middle

        old, new = items[middle], moved[middle]
        toward = new if set_current else old
        away = old if set_current else new
        assert _closest_m(vehicle, toward, passed) < NEAR_M
        assert vehicle.current > middle and middle in vehicle.reached
        assert _distance_m(vehicle.track[-1], away) > MOVE_M / 3
        # Then the new mission's next waypoint, moved with the rest.
        after = next(it for it in moved[middle + 1 :] if it.command == MAV_CMD_NAV_WAYPOINT)
        assert _closest_m(vehicle, after, lambda: vehicle.current > after.seq) < NEAR_M
        assert [(it.x, it.y) for it in vehicle.mission] == [(it.x, it.y) for it in moved]
    finally:
        vehicle.stop()


def test_px4_flies_the_new_item_at_once_and_restarts_where_current_is_flagged(
    fig7_plan: MissionPlan,
) -> None:
    vehicle, connection, items, middle = _fly_to_middle(fig7_plan, "px4")
    try:
        moved = [replace(it, current=0) for it in _moved_east(items, middle)]
        with MavlinkLink(connection) as link:
            link.wait_heartbeat(5.0)
            MissionClient(link).upload(moved)
        assert vehicle.current == middle
        assert _closest_m(vehicle, moved[middle], lambda: vehicle.current > middle) < NEAR_M
        # An upload with its first item flagged current (what a whole-mission upload sends)
        # sends a PX4 vehicle in flight back to that item.
        with MavlinkLink(connection) as link:
            link.wait_heartbeat(5.0)
            MissionClient(link).upload([replace(items[0], current=1), *items[1:]])
        assert vehicle.current == 0
    finally:
        vehicle.stop()
