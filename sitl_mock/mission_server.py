"""The vehicle side of the MAVLink mission protocol (https://mavlink.io/en/services/mission.html).

It drives uploads (requests each item, re-requests after ``item_timeout_s``, gives up with its
mission unchanged when no item has come for its autopilot's upload timeout), serves downloads,
clears and sets the current item; the commands beside it (arming, the start, the mode) are
:mod:`sitl_mock.command_server`'s. What an accepted upload, a clear or a set-current does to
the missions held is :class:`~sitl_mock.held_mission.HeldMission`'s; which items are refused,
:func:`sitl_mock.autopilot.rejection`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

from service.mavlink.dialect import mavlink
from service.mavlink.items import MissionItem
from service.mavlink.link import MavlinkLink
from sitl_mock.autopilot import ACCEPTED_COMMANDS, FLOWN_FRAMES, Autopilot, rejection
from sitl_mock.held_mission import HeldMission, MissionState, VehicleCommands

_MISSION_MESSAGES = frozenset({
    "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL",
})  # fmt: skip
#: Every message the server handles.
HANDLED = sorted(_MISSION_MESSAGES | {"MISSION_ACK", "MISSION_SET_CURRENT"})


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
        self.held = HeldMission(state, vehicle, autopilot)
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
                self.held.store(mission_type, [])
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
            problem = rejection(self.autopilot, item, mission_type)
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
            self.held.store(mission_type, upload.items)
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
            self._send_to(msg, "mission_count", len(self.held.stored(mission_type)), mission_type)

    def _on_mission_request_int(self, msg: Any) -> None:
        state = self.state
        mission_type = int(getattr(msg, "mission_type", 0))
        with state.lock:
            if self._refuses_reading(msg, mission_type):
                return
            seq = int(msg.seq)
            stored = self.held.stored(mission_type)
            if not 0 <= seq < len(stored):
                self._ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
                return
            it = self.held.read_back(stored[seq])
            current = int(seq == state.current and mission_type == 0)
            self._send_to(
                msg, "mission_item_int", it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type,
            )  # fmt: skip

    _on_mission_request = _on_mission_request_int

    def _on_mission_clear_all(self, msg: Any) -> None:
        state = self.state
        mission_type = int(getattr(msg, "mission_type", 0))
        with state.lock:
            self.held.clear(mission_type)
            self._upload = None
            self._ack(msg, mavlink.MAV_MISSION_ACCEPTED, mission_type)

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (in flight: fly it afresh); False where there is none."""
        with self.state.lock:
            return self.held.set_current(seq)

    def _on_mission_set_current(self, msg: Any) -> None:
        if self.set_current(int(msg.seq)):
            self.vehicle.send_mission_current()
