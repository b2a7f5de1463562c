"""An upload as the vehicle receives it: each item requested in turn, re-requested, given up.

The vehicle side of the mission protocol's upload (https://mavlink.io/en/services/mission.html):
MISSION_COUNT starts it, each MISSION_REQUEST_INT is answered by an item, the last one by
MISSION_ACK. It re-requests the awaited item after ``item_timeout_s`` and gives the upload up
with the mission unchanged when no item has come for its autopilot's upload timeout; what the
accepted mission does is :class:`~sitl_mock.held_mission.HeldMission`'s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

from service.mavlink.dialect import mavlink
from service.mavlink.items import MissionItem
from service.mavlink.link import MavlinkLink
from sitl_mock.autopilot import FLOWN_FRAMES, Autopilot, rejection
from sitl_mock.held_mission import HeldMission
from sitl_mock.replies import acknowledge, send_to


@dataclass
class _Upload:
    """One upload in progress."""

    count: int
    mission_type: int = 0
    items: list[MissionItem] = field(default_factory=list)
    last_request: float = 0.0
    #: When the upload began or its last item came (the upload timeout counts from it).
    last_received: float = field(default_factory=time.monotonic)
    #: The message that started or last fed the upload: where re-requests go.
    peer: Any = None


class UploadReceiver:
    """Receives uploads on ``link`` into ``held``: one at a time, as ``autopilot`` does.

    :meth:`on_count`, :meth:`on_item` and :meth:`check_timeout` take ``held.state.lock``;
    :meth:`refuses_reading` and :meth:`cancel` are called with it held.
    """

    def __init__(
        self, link: MavlinkLink, held: HeldMission, capacity: int, item_timeout_s: float,
        upload_timeout_s: float,
    ) -> None:  # fmt: skip
        self.link, self.held, self.state = link, held, held.state
        self.autopilot: Autopilot = held.autopilot
        self.capacity, self.item_timeout_s = capacity, item_timeout_s
        self.upload_timeout_s = upload_timeout_s
        self._upload: _Upload | None = None
        self._completed_count: int | None = None

    def cancel(self) -> None:
        """Drop the upload in progress (a clear of the mission)."""
        self._upload = None

    def refuses_reading(self, msg: Any, mission_type: int) -> bool:
        """ArduPilot DENIES reading a mission type while it is receiving one (until its timeout)."""
        upload = self._upload
        if (
            self.autopilot == "ardupilot"
            and upload is not None
            and (upload.mission_type == mission_type)
        ):
            acknowledge(self.link, msg, mavlink.MAV_MISSION_DENIED, mission_type)
            return True
        return False

    def _request(self, msg: Any, seq: int) -> None:
        assert self._upload is not None
        send_to(self.link, msg, "mission_request_int", seq, self._upload.mission_type)
        self._upload.last_request = time.monotonic()
        self._upload.peer = msg

    def on_count(self, msg: Any) -> None:
        """MISSION_COUNT: begin an upload (or take the mission type's clear, or refuse it)."""
        count = int(msg.count)
        mission_type = int(getattr(msg, "mission_type", 0))
        state = self.state
        with state.lock:
            if count > self.capacity:
                self._upload = None
                state.events.append(f"NO_SPACE for {count} > {self.capacity}")
                acknowledge(self.link, msg, mavlink.MAV_MISSION_NO_SPACE, mission_type)
                return
            if count == 0:
                self.held.store(mission_type, [])
                self._upload = None
                acknowledge(self.link, msg, mavlink.MAV_MISSION_ACCEPTED, mission_type)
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

    def check_timeout(self) -> None:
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
                    acknowledge(self.link, upload.peer, mavlink.MAV_MISSION_OPERATION_CANCELLED,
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

    def on_item(self, msg: Any) -> None:
        """MISSION_ITEM_INT (or the legacy MISSION_ITEM): the next item, or a stray one."""
        state = self.state
        mission_type = int(getattr(msg, "mission_type", 0))
        with state.lock:
            upload = self._upload
            seq = int(msg.seq)
            if upload is None:
                if self._completed_count is not None and seq == self._completed_count - 1:
                    acknowledge(
                        self.link, msg, mavlink.MAV_MISSION_ACCEPTED, mission_type
                    )  # our ACK was lost
                return
            expected = len(upload.items)
            if seq != expected or mission_type != upload.mission_type:
                # ArduPilot NACKs an item out of sequence, PX4 ignores it; neither re-requests
                # (the re-request timer does). A re-request here answered every duplicate with
                # a request, and the ground station's answer to that with a duplicate: one
                # early re-send doubled the rest of the upload (92 s for 230 items, seen in CI).
                if self.autopilot == "ardupilot":
                    acknowledge(self.link, msg, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
                return
            item = self._item_from(msg)
            problem = rejection(self.autopilot, item, mission_type)
            if problem is not None:
                self._upload = None
                state.events.append(f"item {seq} rejected ({problem}); mission kept")
                acknowledge(self.link, msg, problem, mission_type)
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
            acknowledge(self.link, msg, mavlink.MAV_MISSION_ACCEPTED, mission_type)
