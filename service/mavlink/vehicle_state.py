"""What a vehicle is doing now, from its telemetry: mode, position, speeds and current item.

The state is folded from the messages an autopilot streams anyway (HEARTBEAT, GLOBAL_POSITION_INT,
VFR_HUD, MISSION_CURRENT); the mode's name comes from pymavlink's own tables for the autopilot and
vehicle type the HEARTBEAT names (``mavutil.mode_string_v10``), not from a list retyped here.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from typing import Any

from service.mavlink.dialect import mavlink, mavutil
from service.mavlink.link import LinkTimeoutError, MavlinkLink

__all__ = ["MISSION_MODES", "STATE_MESSAGES", "VehicleState", "VehicleStateWatcher"]

#: pymavlink's names of the modes in which a vehicle flies its mission (ArduPilot, PX4).
MISSION_MODES = frozenset({"AUTO", "MISSION"})

#: The messages a state is folded from.
STATE_MESSAGES = ("HEARTBEAT", "GLOBAL_POSITION_INT", "VFR_HUD", "MISSION_CURRENT")
#: MAV_CMD_SET_MESSAGE_INTERVAL for each of these (PX4 ignores REQUEST_DATA_STREAM).
_STREAMED_IDS = (
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_VFR_HUD,
    mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
)


@dataclass(frozen=True)
class VehicleState:
    """One snapshot of a vehicle; None where nothing has been heard yet.

    Attributes
    ----------
    mode
        The flight mode's name (``AUTO``, ``RTL``, ``AUTO_MISSION``, ...).
    armed
        MAV_MODE_FLAG_SAFETY_ARMED of the last HEARTBEAT.
    lat_deg, lon_deg, relative_alt_m
        GLOBAL_POSITION_INT: WGS-84 position, altitude above home.
    groundspeed_m_s, airspeed_m_s, heading_deg
        VFR_HUD.
    current_seq, mission_count
        MISSION_CURRENT: the current item and (MAVLink 2 extension) how many there are.
    velocity_north_m_s, velocity_east_m_s, time_boot_s
        GLOBAL_POSITION_INT: ground velocity, and the vehicle's time since boot.
    age_s
        Seconds since anything was heard from the vehicle when the snapshot was taken.
    """

    mode: str | None = None
    armed: bool | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    relative_alt_m: float | None = None
    groundspeed_m_s: float | None = None
    airspeed_m_s: float | None = None
    heading_deg: float | None = None
    current_seq: int | None = None
    mission_count: int | None = None
    #: GLOBAL_POSITION_INT's ground velocity and the vehicle's clock.
    velocity_north_m_s: float | None = None
    velocity_east_m_s: float | None = None
    time_boot_s: float | None = None
    age_s: float = float("inf")

    def updated(self, msg: Any) -> VehicleState:
        """Return this state with one message folded in (other messages change nothing)."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            return replace(
                self,
                mode=mavutil.mode_string_v10(msg),
                armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
            )
        if kind == "GLOBAL_POSITION_INT":
            lat_deg, lon_deg, alt_m = msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1e3
            return replace(
                self, lat_deg=lat_deg, lon_deg=lon_deg, relative_alt_m=alt_m,
                velocity_north_m_s=msg.vx / 100.0, velocity_east_m_s=msg.vy / 100.0,
                time_boot_s=msg.time_boot_ms / 1000.0,
            )  # fmt: skip
        if kind == "VFR_HUD":
            return replace(
                self,
                groundspeed_m_s=float(msg.groundspeed),
                airspeed_m_s=float(msg.airspeed),
                heading_deg=float(msg.heading),
            )
        if kind == "MISSION_CURRENT":
            total = getattr(msg, "total", 0)
            # total is a MAVLink 2 extension: 0 when the sender leaves it out, 65535 for "unknown".
            count = int(total) if 0 < int(total) < 65535 else self.mission_count
            return replace(self, current_seq=int(msg.seq), mission_count=count)
        return self

    @property
    def flying_mission(self) -> bool:
        """Armed and in the mode that flies the mission (a start would restart it)."""
        return bool(self.armed) and self.mode in MISSION_MODES

    def line(self) -> str:
        """One line for a terminal: ``AUTO armed  -35.36283 149.16523  100 m  18.4 m/s ...``."""

        def num(value: float | None, fmt: str) -> str:
            return "-" if value is None else format(value, fmt)

        armed = {None: "?", True: "armed", False: "disarmed"}[self.armed]
        item = "-" if self.current_seq is None else str(self.current_seq)
        if self.mission_count is not None:
            item += f"/{self.mission_count}"
        return (
            f"{self.mode or '?':<12} {armed:<8}  "
            f"lat {num(self.lat_deg, '.6f')} lon {num(self.lon_deg, '.6f')} "
            f"alt {num(self.relative_alt_m, '.1f')} m  "
            f"gs {num(self.groundspeed_m_s, '.1f')} m/s as {num(self.airspeed_m_s, '.1f')} m/s "
            f"hdg {num(self.heading_deg, '.0f')}  item {item}"
        )

    def to_json(self) -> dict[str, Any]:
        """Return the snapshot as JSON-able values (age_s None when nothing was heard)."""
        out = asdict(self)
        out["age_s"] = None if self.age_s == float("inf") else self.age_s
        return out


class VehicleStateWatcher:
    """Folds a link's telemetry into :class:`VehicleState` snapshots.

    Parameters
    ----------
    link
        A link whose target is set (``link.wait_heartbeat()``).
    rate_hz
        The telemetry rate asked of the vehicle (REQUEST_DATA_STREAM for ArduPilot and
        MAV_CMD_SET_MESSAGE_INTERVAL for PX4 and newer ArduPilot); 0 asks for nothing.
    silent_timeout_s
        A vehicle silent this long ends the watch with :class:`LinkTimeoutError`.
    heartbeat
        The HEARTBEAT the link was opened on, folded in first (mode and armed from the start).
    on_state
        Called with each message and the state it made, after it is folded in.

    Every message heard on the link is folded in through the link's tap, whoever receives it:
    a mission upload on the same link keeps the state current.
    """

    def __init__(
        self,
        link: MavlinkLink,
        rate_hz: float = 4.0,
        silent_timeout_s: float = 5.0,
        heartbeat: Any = None,
        on_state: Callable[[Any, VehicleState], None] | None = None,
    ) -> None:
        self.link = link
        self.silent_timeout_s = silent_timeout_s
        self.state = VehicleState() if heartbeat is None else VehicleState().updated(heartbeat)
        self._on_state = on_state
        link.on_message = self._fold
        if rate_hz > 0:
            self._request_streams(rate_hz)

    def _request_streams(self, rate_hz: float) -> None:
        ts, tc = self.link.target_system, self.link.target_component
        self.link.send(
            "request_data_stream", ts, tc, mavlink.MAV_DATA_STREAM_ALL, max(1, round(rate_hz)), 1
        )
        for message_id in _STREAMED_IDS:
            self.link.send(
                "command_long", ts, tc, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                message_id, 1e6 / rate_hz, 0, 0, 0, 0, 0,
            )  # fmt: skip

    def _fold(self, msg: Any) -> None:
        self.state = self.state.updated(msg)
        if self._on_state is not None:
            self._on_state(msg, self.state)

    def poll(self, duration_s: float) -> VehicleState:
        """Fold in whatever arrives for ``duration_s`` and return the snapshot at its end.

        Raises
        ------
        LinkTimeoutError
            When the vehicle has been silent for ``silent_timeout_s``.
        """
        deadline = time.monotonic() + duration_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                self.link.recv(STATE_MESSAGES, remaining)  # folded in by the tap
            except LinkTimeoutError:
                pass
        age_s = self.link.silent_for_s()
        if age_s >= self.silent_timeout_s:
            raise LinkTimeoutError(STATE_MESSAGES, self.silent_timeout_s)
        self.state = replace(self.state, age_s=age_s)
        return self.state

    def states(self, period_s: float = 1.0, count: int | None = None) -> Iterator[VehicleState]:
        """Yield a snapshot every ``period_s`` (``count`` of them, or until the caller stops)."""
        emitted = 0
        while count is None or emitted < count:
            yield self.poll(period_s)
            emitted += 1
