"""Which autopilot the mock behaves like: its modes, what it flies and accepts, its timeouts.

Facts of ArduPlane and PX4 the mock's servers and its AUTO mode follow, each with where it was
read or seen; :func:`rejection` is the autopilots' check of an uploaded item,
:func:`mode_heartbeat` the HEARTBEAT each mode sends.
"""

from __future__ import annotations

from service.mavlink.dialect import mavlink, mavutil
from service.mavlink.items import GLOBAL_FRAMES, TERRAIN_FRAMES, MissionItem, Profile
from service.mavlink.link import Heartbeat

#: Which autopilot the mock behaves like (its rules at upload and read-back).
Autopilot = Profile
#: ArduPlane's AUTO custom mode and PX4's AUTO.MISSION (main mode in bits 16-23, sub mode in
#: bits 24-31), from pymavlink's mode tables.
ARDUPLANE_AUTO: int = mavutil.mode_mapping_byname(mavlink.MAV_TYPE_FIXED_WING)["AUTO"]
ARDUPLANE_RTL: int = mavutil.mode_mapping_byname(mavlink.MAV_TYPE_FIXED_WING)["RTL"]
PX4_AUTO_MISSION: int = (mavutil.PX4_CUSTOM_MAIN_MODE_AUTO << 16) | (
    mavutil.PX4_CUSTOM_SUB_MODE_AUTO_MISSION << 24
)
PX4_AUTO_LOITER: int = (mavutil.PX4_CUSTOM_MAIN_MODE_AUTO << 16) | (
    mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER << 24
)
# What the mock flies; anything else is refused (UNSUPPORTED) rather than accepted and then
# mis-flown (an RTL or LAND item carries no position, so it would be flown to lat/lon 0).
NAV_COMMANDS = frozenset({
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LOITER_UNLIM,
})  # fmt: skip
DO_COMMANDS = frozenset({mavlink.MAV_CMD_DO_CHANGE_SPEED})
#: What each mission type may hold (the geofence and rally plans of the mission protocol).
ACCEPTED_COMMANDS: dict[int, frozenset[int]] = {
    mavlink.MAV_MISSION_TYPE_MISSION: NAV_COMMANDS | DO_COMMANDS,
    mavlink.MAV_MISSION_TYPE_FENCE: frozenset({
        mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    }),
    mavlink.MAV_MISSION_TYPE_RALLY: frozenset({mavlink.MAV_CMD_NAV_RALLY_POINT}),
}  # fmt: skip
#: No item for this long (s) and an upload is given up: ArduPilot's ``upload_timeout_ms``
#: (MissionItemProtocol.h), PX4's ``MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT``.
UPLOAD_TIMEOUT_S: dict[Autopilot, float] = {"ardupilot": 8.0, "px4": 5.0}
#: The re-request period of an upload (s): ArduPilot's ``wp_recv_timeout_ms`` (1000 ms plus
#: the link's stream slow-down, MissionItemProtocol::update), PX4's
#: ``MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT``.
REQUEST_TIMEOUT_S: dict[Autopilot, float] = {"ardupilot": 1.0, "px4": 0.25}
#: Global frames the mock can fly (it has no terrain data).
FLOWN_FRAMES = GLOBAL_FRAMES - TERRAIN_FRAMES


def rejection(autopilot: Autopilot, item: MissionItem, mission_type: int) -> int | None:
    """Return the MAV_MISSION_RESULT for an item ``autopilot`` would refuse, or None."""
    if item.command not in ACCEPTED_COMMANDS[mission_type]:
        return int(mavlink.MAV_MISSION_UNSUPPORTED)
    if mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
        return None if item.is_global else int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
    if item.command in NAV_COMMANDS and item.frame not in FLOWN_FRAMES:
        return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
    if (
        autopilot == "px4"
        and item.command in DO_COMMANDS
        and item.frame != mavlink.MAV_FRAME_MISSION
    ):
        return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
    return None


def mode_heartbeat(
    autopilot: Autopilot, auto: bool, armed: bool | None = None, rtl: bool = False
) -> Heartbeat:
    """Return the HEARTBEAT of a fixed wing of ``autopilot`` in AUTO, RTL (or loiter) or neither.

    ``armed`` defaults to ``auto``: the mode's custom number is the autopilot's own (ArduPlane
    AUTO / RTL, PX4 AUTO_MISSION / AUTO_LOITER).
    """
    armed = auto if armed is None else armed
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED if auto else 0
    base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    ardupilot = autopilot == "ardupilot"
    custom = 0
    if rtl:
        custom = ARDUPLANE_RTL if ardupilot else PX4_AUTO_LOITER
    elif auto:
        custom = ARDUPLANE_AUTO if ardupilot else PX4_AUTO_MISSION
    autopilot_id = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA if ardupilot else mavlink.MAV_AUTOPILOT_PX4
    return Heartbeat(
        mavlink.MAV_TYPE_FIXED_WING, autopilot_id, base, custom, mavlink.MAV_STATE_ACTIVE
    )
