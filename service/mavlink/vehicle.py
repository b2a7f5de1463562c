"""One vehicle, plain verbs: read its mission back, clear it, set the current item, watch it.

The CLI's ``lowobs mission download|clear|set-current|watch`` and the API's ``/v1/vehicle`` routes
call these, so both open the link, wait for the heartbeat and check the item the same way. Every
failure is a :class:`service.mavlink.link.MavlinkError` (or ``OSError`` for a link that cannot be
opened at all), as in MAVSDK's ``mission_raw``: one client, plain verbs, one error type.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from service.mavlink.dialect import mavlink
from service.mavlink.items import MissionItem
from service.mavlink.link import MavlinkError, MavlinkLink
from service.mavlink.protocol import MissionClient
from service.mavlink.vehicle_state import VehicleState, VehicleStateWatcher

__all__ = [
    "MISSION_TYPES", "ItemOutOfRangeError", "VehicleTarget", "clear_mission", "download_mission",
    "set_current_item", "watch_vehicle",
]  # fmt: skip

#: The mission types by the names the CLI and the API take.
MISSION_TYPES: dict[str, int] = {
    "mission": mavlink.MAV_MISSION_TYPE_MISSION,
    "fence": mavlink.MAV_MISSION_TYPE_FENCE,
    "rally": mavlink.MAV_MISSION_TYPE_RALLY,
}


class ItemOutOfRangeError(MavlinkError):
    """A current item asked for that the vehicle's mission does not hold."""

    def __init__(self, seq: int, count: int) -> None:
        super().__init__(
            f"seq: got {seq}, expected an item of the vehicle's mission, 0..{count - 1}"
            if count
            else f"seq: got {seq}, but the vehicle holds no mission"
        )
        self.seq, self.count = seq, count


@dataclass(frozen=True)
class VehicleTarget:
    """Which vehicle, and how to reach it.

    Attributes
    ----------
    connection
        pymavlink connection string.
    key
        MAVLink 2 signing key (32 bytes) or None.
    heartbeat_timeout_s
        How long to wait for the vehicle's first heartbeat.
    """

    connection: str
    key: bytes | None = None
    heartbeat_timeout_s: float = 10.0


@contextmanager
def _connected(target: VehicleTarget) -> Iterator[tuple[MavlinkLink, Any]]:
    """Open the link and wait for the vehicle's heartbeat: every verb starts here."""
    with MavlinkLink(target.connection, key=target.key) as link:
        yield link, link.wait_heartbeat(target.heartbeat_timeout_s)


@contextmanager
def _client(
    target: VehicleTarget, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
) -> Iterator[MissionClient]:
    with _connected(target) as (link, _):
        yield MissionClient(link, mission_type=mission_type)


def download_mission(
    target: VehicleTarget, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
) -> list[MissionItem]:
    """Return the items the vehicle holds (MISSION, FENCE or RALLY), as it reads them back."""
    with _client(target, mission_type) as client:
        return client.download()


def clear_mission(
    target: VehicleTarget, mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
) -> None:
    """Delete the vehicle's mission (or its fence or rally points)."""
    with _client(target, mission_type) as client:
        client.clear()


def set_current_item(target: VehicleTarget, seq: int) -> int:
    """Make item ``seq`` the vehicle's current one; return how many items its mission holds.

    The mission's size is asked first (MISSION_COUNT), so an item it does not hold is refused
    with :class:`ItemOutOfRangeError` naming the range, not with a bare COMMAND_ACK result.
    """
    with _client(target) as client:
        count = client.count()
        if not 0 <= seq < count:
            raise ItemOutOfRangeError(seq, count)
        client.set_current(seq)
        return count


@contextmanager
def watch_vehicle(
    target: VehicleTarget, rate_hz: float = 4.0, silent_timeout_s: float = 5.0
) -> Iterator[VehicleStateWatcher]:
    """Open the link and return a watcher whose ``states()`` yields snapshots."""
    with _connected(target) as (link, heartbeat):
        yield VehicleStateWatcher(link, rate_hz, silent_timeout_s, heartbeat)


def vehicle_state(target: VehicleTarget, listen_s: float = 1.5) -> VehicleState:
    """Return one snapshot after listening for ``listen_s`` (what the API's GET serves)."""
    with watch_vehicle(target) as watcher:
        return watcher.poll(listen_s)
