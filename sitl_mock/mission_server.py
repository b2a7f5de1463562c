"""The vehicle side of the MAVLink mission protocol (https://mavlink.io/en/services/mission.html).

It drives uploads (requests each item, re-requests after ``item_timeout_s``, gives up with its
mission unchanged when no item has come for its autopilot's upload timeout), serves downloads,
clears and sets the current item; the commands beside it (arming, the start, the mode) are
:mod:`sitl_mock.command_server`'s. What the vehicle does with them is the vehicle's
(:class:`VehicleCommands`).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

from service.mavlink.dialect import mavlink, mavutil
from service.mavlink.items import GLOBAL_FRAMES, TERRAIN_FRAMES, MissionItem, Profile, read_back
from service.mavlink.link import MavlinkLink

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
_MISSION_MESSAGES = frozenset({
    "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL",
})  # fmt: skip
#: Every message the server handles.
HANDLED = sorted(_MISSION_MESSAGES | {"MISSION_ACK", "MISSION_SET_CURRENT"})


@dataclass
class MissionState:
    """The mission the vehicle holds and where it is in it (shared with the flight thread)."""

    mission: list[MissionItem] = field(default_factory=list)
    #: The FENCE and RALLY missions (by MAV_MISSION_TYPE).
    others: dict[int, list[MissionItem]] = field(default_factory=dict)
    current: int = 0
    #: The navigation item being flown. ArduPilot keeps flying it when a new mission is uploaded
    #: in flight, until it is reached or the current item is set (seen on ArduPlane SITL).
    active: MissionItem | None = None
    flying: bool = False
    complete: bool = False
    #: In the mission's final NAV_LOITER_UNLIM.
    loitering: bool = False
    reached: list[int] = field(default_factory=list)
    #: Sim time (s from the flight's start) at which each of :attr:`reached` was reached.
    reached_at_s: list[float] = field(default_factory=list)
    events: list[str] = field(default_factory=list)
    #: (lat deg, lon deg, alt m) of the vehicle's home once it has one (set at the flight's start).
    home: tuple[float, float, float] | None = None
    lock: threading.RLock = field(default_factory=threading.RLock, repr=False)

    @property
    def mission_state(self) -> int:
        """MISSION_CURRENT's mission_state."""
        if self.complete:
            return int(mavlink.MISSION_STATE_COMPLETE)
        if self.flying:
            return int(mavlink.MISSION_STATE_ACTIVE)
        if self.mission:
            return int(mavlink.MISSION_STATE_NOT_STARTED)
        return int(mavlink.MISSION_STATE_NO_MISSION)


class VehicleCommands(Protocol):
    """What the server asks of the vehicle it serves."""

    def begin_flight(self) -> bool:
        """Start flying the mission from its first navigation item (False: nothing to fly)."""

    def arm(self, armed: bool) -> bool:
        """Arm or disarm (False: refused)."""

    def send_mission_current(self) -> None:
        """Report MISSION_CURRENT now."""

    def run_do(self, item: MissionItem) -> None:
        """Run a DO item (DO_CHANGE_SPEED) as the autopilot of the profile does."""

    def track_from_here(self) -> None:
        """Track the next segment from where the aircraft is, not from the last waypoint."""


@dataclass
class _Upload:
    count: int
    mission_type: int = 0
    items: list[MissionItem] = field(default_factory=list)
    last_request: float = 0.0
    #: When the upload began or its last item came (the upload timeout counts from it).
    last_received: float = field(default_factory=time.monotonic)
    #: The message that started or last fed the upload: where re-requests go.
    peer: Any = None


class MissionServer:
    """Answers a ground station's mission-protocol messages on ``link`` for ``vehicle``."""

    def __init__(
        self,
        link: MavlinkLink,
        state: MissionState,
        vehicle: VehicleCommands,
        autopilot: Autopilot,
        capacity: int,
        item_timeout_s: float,
        upload_timeout_s: float,
    ) -> None:
        self.link, self.state, self.vehicle, self.autopilot = link, state, vehicle, autopilot
        self.capacity, self.item_timeout_s = capacity, item_timeout_s
        self.upload_timeout_s = upload_timeout_s
        self._upload: _Upload | None = None
        self._completed_count: int | None = None

    def _send_to(self, msg: Any, name: str, *args: Any) -> None:
        self.link.send(name, msg.get_srcSystem(), msg.get_srcComponent(), *args)

    def _ack(self, msg: Any, result: int, mission_type: int = 0) -> None:
        self._send_to(msg, "mission_ack", result, mission_type)

    def handle(self, msg: Any) -> None:
        """Answer one message (missions of every type in ACCEPTED_COMMANDS)."""
        kind = msg.get_type()
        mission_type = int(getattr(msg, "mission_type", 0))
        if kind in _MISSION_MESSAGES and mission_type not in ACCEPTED_COMMANDS:
            self._ack(msg, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg)

    # -- upload ------------------------------------------------------------------------------
    def _stored(self, mission_type: int) -> list[MissionItem]:
        if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            return self.state.mission
        return self.state.others.get(mission_type, [])

    def _store(self, mission_type: int, items: list[MissionItem]) -> None:
        state = self.state
        if mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            state.others[mission_type] = items
            return
        state.mission = items
        if not (state.flying and items):
            state.current = 1 if self.autopilot == "ardupilot" and len(items) > 1 else 0
            return
        if self.autopilot == "ardupilot":
            # ArduPlane keeps its index and the command it runs: uploaded during AUTO at item
            # 22, it flew on to the old item 22's position, then item 24 of the new mission.
            state.current = min(state.current, len(items) - 1)
            return
        # PX4 takes the new mission's current item from the item uploaded with ``current``
        # set, else keeps its index (mavlink_mission.cpp, mission_base.cpp), and flies the
        # new item there at once.
        flagged = [it.seq for it in items if it.current]
        self._fly_from(flagged[0] if flagged else min(state.current, len(items) - 1))

    def _fly_from(self, seq: int) -> None:
        """Make ``seq`` current in flight: its DO items run, the next navigation item is flown."""
        state = self.state
        state.current = seq
        while state.mission[state.current].command not in NAV_COMMANDS:
            self.vehicle.run_do(state.mission[state.current])
            if state.current + 1 >= len(state.mission):
                break
            state.current += 1
        state.active = state.mission[state.current]

    def _request(self, msg: Any, seq: int) -> None:
        assert self._upload is not None
        self._send_to(msg, "mission_request_int", seq, self._upload.mission_type)
        self._upload.last_request = time.monotonic()
        self._upload.peer = msg

    def _on_mission_count(self, msg: Any) -> None:
        count = int(msg.count)
        mission_type = int(getattr(msg, "mission_type", 0))
        state = self.state
        with state.lock:
            if count > self.capacity:
                self._upload = None
                state.events.append(f"NO_SPACE for {count} > {self.capacity}")
                self._ack(msg, mavlink.MAV_MISSION_NO_SPACE, mission_type)
                return
            if count == 0:
                self._store(mission_type, [])
                self._upload = None
                self._ack(msg, mavlink.MAV_MISSION_ACCEPTED, mission_type)
                return
            upload = self._upload
            if (
                upload is not None and upload.count == count and not upload.items
                and upload.mission_type == mission_type
            ):  # fmt: skip
                self._request(msg, 0)  # a re-sent count: our first request was lost
                return
            self._upload = _Upload(count, mission_type)
            self._completed_count = None
            self._request(msg, 0)

    def check_upload_timeout(self) -> None:
        """Re-request the awaited item after ``item_timeout_s``; give up after the upload timeout.

        The timeout counts from the last item received, as both autopilots count it. ArduPilot
        then says MISSION_ACK OPERATION_CANCELLED (``MissionItemProtocol::update``), PX4 a
        STATUSTEXT "Operation timeout" (``MavlinkMissionManager``).
        """
        with self.state.lock:
            upload = self._upload
            if upload is None:
                return
            now = time.monotonic()
            if now - upload.last_received > self.upload_timeout_s:
                self.state.events.append(
                    f"upload abandoned at item {len(upload.items)} (mission kept)"
                )
                self._upload = None
                if self.autopilot == "ardupilot":
                    self._ack(upload.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED,
                              upload.mission_type)  # fmt: skip
                else:
                    self.link.send("statustext", mavlink.MAV_SEVERITY_CRITICAL,
                                   b"Operation timeout")  # fmt: skip
                return
            if now - upload.last_request >= self.item_timeout_s:
                self._request(upload.peer, len(upload.items))

    def _item_from(self, msg: Any) -> MissionItem:
        item = MissionItem.of(msg)
        if msg.get_type() == "MISSION_ITEM" and item.frame in FLOWN_FRAMES:
            # The legacy float message carries degrees.
            item = replace(item, x=round(msg.x * 1e7), y=round(msg.y * 1e7))
        return item

    def _rejection(self, item: MissionItem, mission_type: int) -> int | None:
        """MAV_MISSION_RESULT for an item this autopilot would refuse, or None."""
        if item.command not in ACCEPTED_COMMANDS[mission_type]:
            return int(mavlink.MAV_MISSION_UNSUPPORTED)
        if mission_type != mavlink.MAV_MISSION_TYPE_MISSION:
            return None if item.is_global else int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        if item.command in NAV_COMMANDS and item.frame not in FLOWN_FRAMES:
            return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        if (
            self.autopilot == "px4"
            and item.command in DO_COMMANDS
            and item.frame != mavlink.MAV_FRAME_MISSION
        ):
            return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        return None

    def _on_mission_item_int(self, msg: Any) -> None:
        state = self.state
        mission_type = int(getattr(msg, "mission_type", 0))
        with state.lock:
            upload = self._upload
            seq = int(msg.seq)
            if upload is None:
                if self._completed_count is not None and seq == self._completed_count - 1:
                    self._ack(msg, mavlink.MAV_MISSION_ACCEPTED, mission_type)  # our ACK was lost
                return
            expected = len(upload.items)
            if seq != expected or mission_type != upload.mission_type:
                # ArduPilot NACKs an item out of sequence, PX4 ignores it; neither re-requests
                # (the re-request timer does). A re-request here answered every duplicate with
                # a request, and the ground station's answer to that with a duplicate: one
                # early re-send doubled the rest of the upload (92 s for 230 items, seen in CI).
                if self.autopilot == "ardupilot":
                    self._ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
                return
            item = self._item_from(msg)
            problem = self._rejection(item, mission_type)
            if problem is not None:
                self._upload = None
                state.events.append(f"item {seq} rejected ({problem}); mission kept")
                self._ack(msg, problem, mission_type)
                return
            upload.items.append(item)
            upload.last_received = time.monotonic()
            if len(upload.items) < upload.count:
                self._request(msg, len(upload.items))
                return
            self._store(mission_type, upload.items)
            self._upload = None
            self._completed_count = len(upload.items)
            state.events.append(
                f"mission (type {mission_type}) of {len(upload.items)} items accepted"
            )
            self._ack(msg, mavlink.MAV_MISSION_ACCEPTED, mission_type)

    _on_mission_item = _on_mission_item_int

    # -- download, clear, current ------------------------------------------------------------
    def _refuses_reading(self, msg: Any, mission_type: int) -> bool:
        """ArduPilot DENIES reading a mission type while it is receiving one (until its timeout)."""
        upload = self._upload
        if (
            self.autopilot == "ardupilot"
            and upload is not None
            and (upload.mission_type == mission_type)
        ):
            self._ack(msg, mavlink.MAV_MISSION_DENIED, mission_type)
            return True
        return False

    def _on_mission_request_list(self, msg: Any) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        with self.state.lock:
            if self._refuses_reading(msg, mission_type):
                return
            self._send_to(msg, "mission_count", len(self._stored(mission_type)), mission_type)

    def _on_mission_request_int(self, msg: Any) -> None:
        state = self.state
        mission_type = int(getattr(msg, "mission_type", 0))
        with state.lock:
            if self._refuses_reading(msg, mission_type):
                return
            seq = int(msg.seq)
            stored = self._stored(mission_type)
            if not 0 <= seq < len(stored):
                self._ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
                return
            it = self._read_back(stored[seq])
            current = int(seq == state.current and mission_type == 0)
            self._send_to(
                msg, "mission_item_int", it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type,
            )  # fmt: skip

    _on_mission_request = _on_mission_request_int

    def _read_back(self, item: MissionItem) -> MissionItem:
        """Return the item as this autopilot reports it (ArduPilot: its own home at seq 0)."""
        home = self.state.home
        if (
            self.autopilot == "ardupilot"
            and item.seq == 0
            and home is not None
            and (item.mission_type == mavlink.MAV_MISSION_TYPE_MISSION)
        ):
            lat, lon, alt = home
            item = replace(
                item, frame=mavlink.MAV_FRAME_GLOBAL, x=round(lat * 1e7), y=round(lon * 1e7), z=alt
            )
        return read_back(self.autopilot, item)

    def _on_mission_clear_all(self, msg: Any) -> None:
        state = self.state
        mission_type = int(getattr(msg, "mission_type", 0))
        with state.lock:
            self._store(mission_type, [])
            self._upload = None
            if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
                state.current, state.flying, state.active = 0, False, None
            self._ack(msg, mavlink.MAV_MISSION_ACCEPTED, mission_type)

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (in flight: fly it afresh); False where there is none."""
        state = self.state
        with state.lock:
            if not 0 <= seq < len(state.mission):
                return False
            state.complete = False
            if state.flying:
                # Both autopilots start the item afresh (ArduPlane SITL: "Mission: 22 WP", then
                # it flew to the item's new position).
                state.events.append(f"current item set to {seq} in flight")
                self._fly_from(seq)
                if self.autopilot == "ardupilot":
                    # From where it is: ArduPlane's set-current handlers clear
                    # auto_state.next_wp_crosstrack, so set_next_WP takes prev_WP_loc =
                    # current_loc, not the last waypoint reached (GCS_Mavlink.cpp, commands.cpp).
                    self.vehicle.track_from_here()
            else:
                state.current = seq
            return True

    def _on_mission_set_current(self, msg: Any) -> None:
        if self.set_current(int(msg.seq)):
            self.vehicle.send_mission_current()
