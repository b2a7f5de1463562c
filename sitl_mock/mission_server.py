"""The vehicle side of the MAVLink mission protocol (https://mavlink.io/en/services/mission.html).

It takes uploads (:class:`~sitl_mock.mission_upload.UploadReceiver`: each item requested,
re-requested after ``item_timeout_s``, the upload given up with the mission unchanged when no
item has come for its autopilot's upload timeout), serves downloads, clears and sets the
current item; the commands beside it (arming, the start, the mode) are
:mod:`sitl_mock.command_server`'s. What an accepted upload, a clear or a set-current does to
the missions held is :class:`~sitl_mock.held_mission.HeldMission`'s; which items are refused,
:func:`sitl_mock.autopilot.rejection`.
"""

from __future__ import annotations

from typing import Any

from service.mavlink.dialect import mavlink
from service.mavlink.link import MavlinkLink
from sitl_mock.autopilot import ACCEPTED_COMMANDS, Autopilot
from sitl_mock.held_mission import HeldMission, MissionState, VehicleCommands
from sitl_mock.mission_upload import UploadReceiver
from sitl_mock.replies import acknowledge, send_to

_MISSION_MESSAGES = frozenset({
    "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
    "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL",
})  # fmt: skip
#: Every message the server handles.
HANDLED = sorted(_MISSION_MESSAGES | {"MISSION_ACK", "MISSION_SET_CURRENT"})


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
        #: The upload in progress, if any.
        self.upload = UploadReceiver(link, self.held, capacity, item_timeout_s, upload_timeout_s)

    def handle(self, msg: Any) -> None:
        """Answer one message (missions of every type in ACCEPTED_COMMANDS)."""
        kind = msg.get_type()
        mission_type = int(getattr(msg, "mission_type", 0))
        if kind in _MISSION_MESSAGES and mission_type not in ACCEPTED_COMMANDS:
            acknowledge(self.link, msg, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg)

    # -- upload ------------------------------------------------------------------------------
    def _on_mission_count(self, msg: Any) -> None:
        self.upload.on_count(msg)

    def _on_mission_item_int(self, msg: Any) -> None:
        self.upload.on_item(msg)

    _on_mission_item = _on_mission_item_int

    def check_upload_timeout(self) -> None:
        """Re-request the awaited item, or give the upload up (:class:`UploadReceiver`)."""
        self.upload.check_timeout()

    # -- download, clear, current ------------------------------------------------------------
    def _on_mission_request_list(self, msg: Any) -> None:
        mission_type = int(getattr(msg, "mission_type", 0))
        with self.state.lock:
            if self.upload.refuses_reading(msg, mission_type):
                return
            send_to(
                self.link, msg, "mission_count", len(self.held.stored(mission_type)), mission_type
            )

    def _on_mission_request_int(self, msg: Any) -> None:
        state = self.state
        mission_type = int(getattr(msg, "mission_type", 0))
        with state.lock:
            if self.upload.refuses_reading(msg, mission_type):
                return
            seq = int(msg.seq)
            stored = self.held.stored(mission_type)
            if not 0 <= seq < len(stored):
                acknowledge(self.link, msg, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
                return
            it = self.held.read_back(stored[seq])
            current = int(seq == state.current and mission_type == 0)
            send_to(self.link,
                msg, "mission_item_int", it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type,
            )  # fmt: skip

    _on_mission_request = _on_mission_request_int

    def _on_mission_clear_all(self, msg: Any) -> None:
        state = self.state
        mission_type = int(getattr(msg, "mission_type", 0))
        with state.lock:
            self.held.clear(mission_type)
            self.upload.cancel()
            acknowledge(self.link, msg, mavlink.MAV_MISSION_ACCEPTED, mission_type)

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current item (in flight: fly it afresh); False where there is none."""
        with self.state.lock:
            return self.held.set_current(seq)

    def _on_mission_set_current(self, msg: Any) -> None:
        if self.set_current(int(msg.seq)):
            self.vehicle.send_mission_current()
