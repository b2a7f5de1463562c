"""The autopilot's own guard: exclusion circles for the zones a plan avoids, and a rally point.

A planned mission keeps out of the engagement zones it was meant to avoid only while the
aircraft follows it. Uploaded as a FENCE mission (MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, one circle
per avoided zone) the autopilot itself keeps the aircraft out if it drifts (once the operator
enables the fence: ArduPilot's FENCE_ENABLE, PX4's GF_ACTION), and a RALLY point outside every
zone (the final loiter's centre, clear of them by construction) is where a failsafe return goes
instead of straight home. Zones the plan does enter (a target inside one) get no fence: the
autopilot would stop the mission at their edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.document import PlanDocument
from planner.ends import Loiter
from planner.geodesy import local_to_geodetic
from planner.scenario import Radar
from service.mavlink.dialect import mavlink
from service.mavlink.items import MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MissionItem

MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: int = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
MAV_CMD_NAV_RALLY_POINT: int = mavlink.MAV_CMD_NAV_RALLY_POINT
MAV_MISSION_TYPE_FENCE: int = mavlink.MAV_MISSION_TYPE_FENCE
MAV_MISSION_TYPE_RALLY: int = mavlink.MAV_MISSION_TYPE_RALLY


@dataclass(frozen=True)
class Geofence:
    """The fence and rally missions of one plan, and which zones each circle stands for."""

    fence_items: list[MissionItem]
    rally_items: list[MissionItem]
    #: Radar names whose zone became an exclusion circle, in fence order.
    fenced: list[str]
    #: Radar names whose zone the plan enters (no circle: the mission flies there).
    entered: list[str]


def avoided_radars(plan: PlanDocument) -> tuple[list[Radar], list[Radar]]:
    """Split the radars into those whose zone the planned track never enters, and the rest."""
    samples = plan.track()
    avoided: list[Radar] = []
    entered: list[Radar] = []
    for radar in plan.scenario.radars:
        distance = np.hypot(samples.north_km - radar.north_km, samples.east_km - radar.east_km)
        (avoided if float(distance.min()) > radar.engagement_radius_km else entered).append(radar)
    return avoided, entered


def geofence(plan: PlanDocument, loiter: Loiter) -> Geofence:
    """Return the exclusion circles (FENCE) of ``plan`` and a rally point (RALLY) at ``loiter``."""
    scenario = plan.scenario
    avoided, entered = avoided_radars(plan)
    fence = []
    for seq, radar in enumerate(avoided):
        centre = local_to_geodetic(scenario.origin, radar.north_km, radar.east_km, 0.0)
        fence.append(
            MissionItem(
                seq, MAV_FRAME_GLOBAL, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 0, 0,
                1000.0 * radar.engagement_radius_km, 0.0, 0.0, 0.0,
                round(float(centre.lat_deg) * 1e7), round(float(centre.lon_deg) * 1e7), 0.0,
                MAV_MISSION_TYPE_FENCE,
            )
        )  # fmt: skip
    point = local_to_geodetic(scenario.origin, loiter.north_km, loiter.east_km, 0.0)
    rally = [
        MissionItem(
            0, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_CMD_NAV_RALLY_POINT, 0, 0, 0.0, 0.0, 0.0, 0.0,
            round(float(point.lat_deg) * 1e7), round(float(point.lon_deg) * 1e7),
            1000.0 * scenario.vehicle.altitude_km, MAV_MISSION_TYPE_RALLY,
        )
    ]  # fmt: skip
    return Geofence(fence, rally, [r.name for r in avoided], [r.name for r in entered])
