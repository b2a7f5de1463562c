"""MISSION_ITEM_INT as a dataclass; the frames and commands lowobs uses, from pymavlink's dialect.

This module is what the protocol, the files, the mock vehicle and the conversion share; it needs
nothing of the planner.
"""

from __future__ import annotations

from dataclasses import astuple, dataclass, replace
from typing import Any, Literal

from service.mavlink.dialect import mavlink

#: The autopilots lowobs writes missions for; each reads items back in its own way.
Profile = Literal["ardupilot", "px4"]
PROFILES: tuple[Profile, ...] = ("ardupilot", "px4")

MAV_CMD_NAV_WAYPOINT: int = mavlink.MAV_CMD_NAV_WAYPOINT
MAV_CMD_DO_CHANGE_SPEED: int = mavlink.MAV_CMD_DO_CHANGE_SPEED
MAV_CMD_NAV_TAKEOFF: int = mavlink.MAV_CMD_NAV_TAKEOFF
MAV_CMD_NAV_LOITER_UNLIM: int = mavlink.MAV_CMD_NAV_LOITER_UNLIM
MAV_FRAME_GLOBAL: int = mavlink.MAV_FRAME_GLOBAL
MAV_FRAME_GLOBAL_RELATIVE_ALT: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
MAV_FRAME_MISSION: int = mavlink.MAV_FRAME_MISSION
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
MAV_MISSION_TYPE_MISSION: int = mavlink.MAV_MISSION_TYPE_MISSION
#: Frames whose x/y are latitude/longitude (degE7 in MISSION_ITEM_INT): every MAV_FRAME_GLOBAL*.
GLOBAL_FRAMES: frozenset[int] = frozenset(
    value
    for value, entry in mavlink.enums["MAV_FRAME"].items()
    if entry.name.startswith("MAV_FRAME_GLOBAL")
)
#: The global frames whose altitude is above terrain (needs terrain data to fly).
TERRAIN_FRAMES: frozenset[int] = frozenset(
    value for value, entry in mavlink.enums["MAV_FRAME"].items() if "TERRAIN" in entry.name
)

#: The profile of each autopilot a HEARTBEAT may name (others: unknown, nothing to check).
_AUTOPILOT_PROFILES: dict[int, Profile] = {
    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot",
    mavlink.MAV_AUTOPILOT_PX4: "px4",
}


def profile_of_autopilot(autopilot: int) -> Profile | None:
    """Return the profile of a HEARTBEAT's ``autopilot`` (MAV_AUTOPILOT), or None if unknown."""
    return _AUTOPILOT_PROFILES.get(int(autopilot))


#: Each ``*_INT`` frame and the frame it is (MISSION_ITEM_INT sends degE7 whichever is named).
BASE_FRAMES: dict[int, int] = {
    value: getattr(mavlink, entry.name.removesuffix("_INT"))
    for value, entry in mavlink.enums["MAV_FRAME"].items()
    if entry.name.endswith("_INT") and hasattr(mavlink, entry.name.removesuffix("_INT"))
}
#: ArduPilot stores NAV_WAYPOINT's acceptance radius in one byte of whole metres.
ARDUPILOT_MAX_ACCEPTANCE_M = 255.0


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT, field for field (x, y in degE7 for global frames, z in m)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MAV_MISSION_TYPE_MISSION

    @classmethod
    def of(cls, source: Any) -> MissionItem:
        """Read the MISSION_ITEM_INT fields of any object that has them.

        A pymavlink MISSION_ITEM_INT, a MAVSDK ``MissionItem`` of either plugin, a stored dict's
        namespace: one conversion instead of one per peer.
        """
        return cls(
            int(source.seq), int(source.frame), int(source.command), int(source.current),
            int(source.autocontinue), float(source.param1), float(source.param2),
            float(source.param3), float(source.param4), int(source.x), int(source.y),
            float(source.z), int(getattr(source, "mission_type", 0)),
        )  # fmt: skip

    def fields(self) -> tuple[Any, ...]:
        """Return the fields in MISSION_ITEM_INT order (seq ... z, mission_type)."""
        return astuple(self)

    @property
    def is_global(self) -> bool:
        """Whether x/y are latitude/longitude."""
        return self.frame in GLOBAL_FRAMES

    @property
    def lat_deg(self) -> float:
        """Latitude of a global-frame item."""
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        """Longitude of a global-frame item."""
        return self.y / 1e7


def read_back(profile: Profile | None, item: MissionItem) -> MissionItem:
    """Return ``item`` as the autopilot of ``profile`` reads it back after storing it.

    ArduPilot (seen on ArduPlane SITL, README: From plan to autopilot) stores no frame of its own:
    a position item comes back in the non-INT form of its frame (6 -> 3), a command without a
    position in GLOBAL (2 -> 0), and NAV_WAYPOINT's acceptance radius truncated to whole metres
    (at most 255); its seq 0 is the vehicle's own home, which no upload sets. Fence and rally
    items come back with autocontinue 0, a fence item in GLOBAL whatever it was sent in. Other
    profiles (and None) read back what was sent.
    """
    if profile != "ardupilot":
        return item
    frame = BASE_FRAMES.get(item.frame, item.frame) if item.is_global else MAV_FRAME_GLOBAL
    param2 = item.param2
    if item.command == MAV_CMD_NAV_WAYPOINT:
        param2 = float(min(int(param2), int(ARDUPILOT_MAX_ACCEPTANCE_M)))
    autocontinue = item.autocontinue
    if item.mission_type != MAV_MISSION_TYPE_MISSION:
        autocontinue = 0
        if item.mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
            frame = MAV_FRAME_GLOBAL
    return replace(item, frame=frame, param2=param2, autocontinue=autocontinue)


def straight_line_items(count: int) -> list[MissionItem]:
    """``count`` NAV_WAYPOINTs on a line near 35 N 117 W at 12 km (protocol tests and benches)."""
    return [
        MissionItem(
            i,
            MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            MAV_CMD_NAV_WAYPOINT,
            int(i == 0),
            1,
            0.0,
            50.0,
            0.0,
            0.0,
            350_000_000 + 1000 * i,
            -1_170_000_000 + 700 * i,
            12_000.0,
        )
        for i in range(count)
    ]
