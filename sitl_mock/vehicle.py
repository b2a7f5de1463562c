"""A mock fixed-wing vehicle that speaks the MAVLink mission protocol and flies what it holds.

Vehicle side of https://mavlink.io/en/services/mission.html: it drives uploads (requests each
item, re-requests after ``item_timeout_s``, gives up after 5 tries with its mission unchanged),
serves downloads, clears, sets the current item, and on MAV_CMD_MISSION_START (or a mode change to
AUTO) flies the mission with point-mass fixed-wing kinematics: commanded ground speed with an
acceleration limit, a turn-rate limit from the bank-angle limit (omega = g tan(phi) / v), L1-style
tracking of the straight segment between waypoints, and each item's acceptance radius. It sends
HEARTBEAT at 1 Hz and GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, MISSION_CURRENT and
MISSION_ITEM_REACHED at rates an autopilot uses, and records the flown track (1 s of sim time).
"""

from __future__ import annotations

import json
import math
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from planner.scenario import Origin
from service.geodesy import geodetic_to_local, local_to_geodetic
from service.mavlink_link import Heartbeat, LinkTimeoutError, MavlinkLink, mavlink
from service.mission_items import MissionItem

Autopilot = Literal["ardupilot", "px4"]
GRAVITY_M_S2 = 9.80665
#: ArduPlane's AUTO custom mode; PX4's AUTO.MISSION (main 4, sub 4 in the top bytes).
ARDUPLANE_AUTO = 10
PX4_AUTO_MISSION = (4 << 16) | (4 << 24)
# What the mock flies; anything else is refused (UNSUPPORTED) rather than accepted and then
# mis-flown (an RTL or LAND item carries no position, so it would be flown to lat/lon 0).
_NAV_COMMANDS = {mavlink.MAV_CMD_NAV_WAYPOINT}
_DO_COMMANDS = {mavlink.MAV_CMD_DO_CHANGE_SPEED}
_GLOBAL_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}


@dataclass(frozen=True)
class VehicleConfig:
    """What the mock is and how it behaves.

    Attributes
    ----------
    autopilot
        Heartbeat autopilot type and the profile's rules (ArduPilot: seq 0 is home; PX4:
        DO_CHANGE_SPEED only in MAV_FRAME_MISSION).
    capacity
        Most items it stores; a larger MISSION_COUNT gets NO_SPACE.
    time_scale
        Simulated seconds per wall second.
    max_bank_deg
        Bank-angle limit, which sets the turn-rate limit.
    cruise_speed_m_s
        Speed before any DO_CHANGE_SPEED.
    item_timeout_s, retries
        Re-request period during an upload, and how many re-requests before giving up.
    """

    autopilot: Autopilot = "ardupilot"
    capacity: int = 724
    time_scale: float = 1.0
    max_bank_deg: float = 60.0
    cruise_speed_m_s: float = 200.0
    max_accel_m_s2: float = 5.0
    item_timeout_s: float = 0.25
    retries: int = 5
    sim_step_s: float = 0.2
    system_id: int = 1
    component_id: int = mavlink.MAV_COMP_ID_AUTOPILOT1


@dataclass
class FlownSample:
    """One recorded instant of the flight (sim time from the start command)."""

    t_s: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    velocity_north_m_s: float
    velocity_east_m_s: float


@dataclass
class _Upload:
    count: int
    items: list[MissionItem] = field(default_factory=list)
    last_request: float = 0.0
    tries: int = 0
    #: The message that started or last fed the upload: where re-requests go.
    peer: Any = None


class MockVehicle:
    """The mock: call :meth:`start` (threads) and :meth:`stop`; or use it as a context manager."""

    def __init__(
        self, connection: str, config: VehicleConfig | None = None, key: bytes | None = None
    ):
        self.config = config or VehicleConfig()
        autopilot = (
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            if self.config.autopilot == "ardupilot"
            else mavlink.MAV_AUTOPILOT_PX4
        )
        self._autopilot_id = autopilot
        self.link = MavlinkLink(
            connection,
            source_system=self.config.system_id,
            source_component=self.config.component_id,
            key=key,
            heartbeat=self._heartbeat(auto=False),
        )
        self.mission: list[MissionItem] = []
        self.current = 0
        self.flying = False
        self.complete = False
        self.reached: list[int] = []
        self.track: list[FlownSample] = []
        self.events: list[str] = []
        self._lock = threading.RLock()
        self._upload: _Upload | None = None
        self._completed_count: int | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        # Flight state (local NED about the start point, m; heading rad from north).
        self._home: Origin | None = None
        self._nav_cache: tuple[Any, np.ndarray] = (None, np.zeros(2))
        self._pos = np.zeros(2)
        self._alt_m = 0.0
        self._heading = 0.0
        self._speed = self.config.cruise_speed_m_s
        self._commanded_speed = self.config.cruise_speed_m_s
        self._bank = 0.0
        self._sim_t = 0.0
        self._prev_wp: np.ndarray | None = None

    # -- lifecycle -------------------------------------------------------------------------------
    def _heartbeat(self, auto: bool) -> Heartbeat:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED if auto else 0
        )
        custom = (
            (ARDUPLANE_AUTO if self.config.autopilot == "ardupilot" else PX4_AUTO_MISSION)
            if auto
            else 0
        )
        return Heartbeat(
            mavlink.MAV_TYPE_FIXED_WING, self._autopilot_id, base, custom, mavlink.MAV_STATE_ACTIVE
        )

    def start(self) -> MockVehicle:
        """Start the protocol, flight and telemetry threads."""
        for target, name in (
            (self._serve, "mavlink"),
            (self._fly, "flight"),
            (self._telemetry, "telemetry"),
        ):
            thread = threading.Thread(target=target, name=f"mock-{name}", daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self) -> None:
        """Stop every thread and close the link."""
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self.link.close()

    def __enter__(self) -> MockVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait_complete(self, timeout_s: float) -> bool:
        """Wait until the last item is reached (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.complete:
                return True
            time.sleep(0.05)
        return self.complete

    # -- protocol --------------------------------------------------------------------------------
    def _send_to(self, msg: Any, name: str, *args: Any) -> None:
        self.link.send(name, msg.get_srcSystem(), msg.get_srcComponent(), *args)

    def _ack(self, msg: Any, result: int, mission_type: int = 0) -> None:
        self._send_to(msg, "mission_ack", result, mission_type)

    def _serve(self) -> None:
        awaited = [
            "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
            "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
            "MISSION_SET_CURRENT", "COMMAND_LONG",
        ]  # fmt: skip
        while not self._stop.is_set():
            try:
                msg = self.link.recv(awaited, min(self.config.item_timeout_s, 0.05))
            except LinkTimeoutError:
                self._check_upload_timeout()
                continue
            except OSError:
                continue
            try:
                self._handle(msg)
            except Exception as exc:  # one bad message must not kill the vehicle
                self.events.append(f"error handling {msg.get_type()}: {exc!r}")
            self._check_upload_timeout()

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        mission_type = int(getattr(msg, "mission_type", 0))
        if (
            kind
            in (
                "MISSION_COUNT",
                "MISSION_ITEM_INT",
                "MISSION_ITEM",
                "MISSION_REQUEST_LIST",
                "MISSION_REQUEST_INT",
                "MISSION_REQUEST",
                "MISSION_CLEAR_ALL",
            )
            and mission_type
        ):
            self._ack(msg, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)  # fence/rally: none
            return
        handler = getattr(self, f"_on_{kind.lower()}", None)
        if handler is not None:
            handler(msg)

    def _request(self, msg: Any, seq: int) -> None:
        self._send_to(msg, "mission_request_int", seq, 0)
        assert self._upload is not None
        self._upload.last_request = time.monotonic()
        self._upload.peer = msg

    def _on_mission_count(self, msg: Any) -> None:
        count = int(msg.count)
        with self._lock:
            if count > self.config.capacity:
                self._upload = None
                self.events.append(f"NO_SPACE for {count} > {self.config.capacity}")
                self._ack(msg, mavlink.MAV_MISSION_NO_SPACE)
                return
            if count == 0:
                self.mission, self.current, self._upload = [], 0, None
                self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)
                return
            if self._upload is not None and self._upload.count == count and not self._upload.items:
                self._request(msg, 0)  # a re-sent count: our first request was lost
                return
            self._upload = _Upload(count)
            self._completed_count = None
            self._request(msg, 0)

    def _check_upload_timeout(self) -> None:
        with self._lock:
            upload = self._upload
            if (
                upload is None
                or time.monotonic() - upload.last_request < self.config.item_timeout_s
            ):
                return
            upload.tries += 1
            if upload.tries > self.config.retries:
                self.events.append(f"upload abandoned at item {len(upload.items)} (mission kept)")
                self._upload = None
                return
            self._request(upload.peer, len(upload.items))

    def _item_from(self, msg: Any) -> MissionItem:
        item = MissionItem.of(msg)
        if msg.get_type() == "MISSION_ITEM" and item.frame in _GLOBAL_FRAMES:
            # The legacy float message carries degrees.
            item = replace(item, x=round(msg.x * 1e7), y=round(msg.y * 1e7))
        return item

    def _rejection(self, item: MissionItem) -> int | None:
        """MAV_MISSION_RESULT for an item this autopilot would refuse, or None."""
        if item.command not in _NAV_COMMANDS | _DO_COMMANDS:
            return int(mavlink.MAV_MISSION_UNSUPPORTED)
        if item.command in _NAV_COMMANDS and item.frame not in _GLOBAL_FRAMES:
            return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        if (
            self.config.autopilot == "px4"
            and item.command in _DO_COMMANDS
            and item.frame != mavlink.MAV_FRAME_MISSION
        ):
            return int(mavlink.MAV_MISSION_UNSUPPORTED_FRAME)
        return None

    def _on_mission_item_int(self, msg: Any) -> None:
        with self._lock:
            upload = self._upload
            seq = int(msg.seq)
            if upload is None:
                if self._completed_count is not None and seq == self._completed_count - 1:
                    self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)  # our ACK was lost
                return
            expected = len(upload.items)
            if seq != expected:
                if self.config.autopilot == "ardupilot":
                    self._ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)  # and carry on
                self._request(msg, expected)
                return
            item = self._item_from(msg)
            problem = self._rejection(item)
            if problem is not None:
                self._upload = None
                self.events.append(f"item {seq} rejected ({problem}); mission kept")
                self._ack(msg, problem)
                return
            upload.items.append(item)
            upload.tries = 0
            if len(upload.items) < upload.count:
                self._request(msg, len(upload.items))
                return
            self.mission = upload.items
            self.current = (
                1 if self.config.autopilot == "ardupilot" and len(self.mission) > 1 else 0
            )
            self._upload = None
            self._completed_count = len(self.mission)
            self.events.append(f"mission of {len(self.mission)} items accepted")
            self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)

    _on_mission_item = _on_mission_item_int

    def _on_mission_request_list(self, msg: Any) -> None:
        with self._lock:
            self._send_to(msg, "mission_count", len(self.mission), 0)

    def _on_mission_request_int(self, msg: Any) -> None:
        with self._lock:
            seq = int(msg.seq)
            if not 0 <= seq < len(self.mission):
                self._ack(msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)
                return
            it = self.mission[seq]
            self._send_to(
                msg, "mission_item_int", it.seq, it.frame, it.command,
                1 if seq == self.current else 0, it.autocontinue, it.param1, it.param2,
                it.param3, it.param4, it.x, it.y, it.z, 0,
            )  # fmt: skip

    _on_mission_request = _on_mission_request_int

    def _on_mission_clear_all(self, msg: Any) -> None:
        with self._lock:
            self.mission, self.current, self._upload = [], 0, None
            self.flying = False
            self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)

    def _set_current(self, seq: int) -> bool:
        with self._lock:
            if not 0 <= seq < len(self.mission):
                return False
            self.current = seq
            self.complete = False
            return True

    def _on_mission_set_current(self, msg: Any) -> None:
        if self._set_current(int(msg.seq)):
            self._send_mission_current()

    def _command_ack(self, msg: Any, command: int, result: int) -> None:
        self.link.send(
            "command_ack", command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _on_command_long(self, msg: Any) -> None:
        command = int(msg.command)
        accepted, denied = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
        if command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
            ok = self._set_current(int(msg.param1))
            self._command_ack(msg, command, accepted if ok else denied)
            if ok:
                self._send_mission_current()
        elif command == mavlink.MAV_CMD_MISSION_START:
            self._command_ack(msg, command, accepted if self._begin_flight() else denied)
        elif command == mavlink.MAV_CMD_DO_SET_MODE:
            auto = int(msg.param2) in (ARDUPLANE_AUTO, PX4_AUTO_MISSION, 4)
            ok = self._begin_flight() if auto else True
            self._command_ack(msg, command, accepted if ok else denied)
        elif command == mavlink.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == 148:
            self._command_ack(msg, command, accepted)
            self._send_autopilot_version(msg)
        elif command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._command_ack(msg, command, accepted)
            self._send_autopilot_version(msg)
        else:
            self._command_ack(msg, command, mavlink.MAV_RESULT_UNSUPPORTED)

    def _send_autopilot_version(self, msg: Any) -> None:
        capabilities = (
            mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
        )
        self.link.send(
            "autopilot_version", capabilities, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0,
        )  # fmt: skip

    # -- flight ----------------------------------------------------------------------------------
    def _nav_position(self, item: MissionItem) -> tuple[np.ndarray, float]:
        assert self._home is not None
        key = (item.seq, item.x, item.y)
        if self._nav_cache[0] != key:
            n, e, _ = geodetic_to_local(self._home, item.x / 1e7, item.y / 1e7)
            self._nav_cache = (key, np.array([float(n), float(e)]) * 1000.0)
        return self._nav_cache[1], float(item.z)

    def _begin_flight(self) -> bool:
        with self._lock:
            navs = [
                i for i, it in enumerate(self.mission)
                if it.command == mavlink.MAV_CMD_NAV_WAYPOINT
                and not (self.config.autopilot == "ardupilot" and i == 0)
            ]  # fmt: skip
            if not navs:
                return False
            first = self.mission[navs[0]]
            self._home = Origin(lat_deg=first.x / 1e7, lon_deg=first.y / 1e7, alt_m=0.0)
            self._pos = np.zeros(2)
            self._alt_m = first.z
            following = [i for i in navs if i > navs[0]]
            if following:
                target, _ = self._nav_position(self.mission[following[0]])
                self._heading = math.atan2(target[1], target[0])
            for it in self.mission[: navs[0]]:
                if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and it.param2 > 0:
                    self._commanded_speed = self._speed = it.param2
            self.current = navs[0]
            self._prev_wp = None
            self._sim_t = 0.0
            self.track = []
            self.reached = []
            self.complete = False
            self.flying = True
            self.link.set_heartbeat(self._heartbeat(auto=True))
            self.events.append(f"flight started at item {self.current}")
            return True

    def _advance(self) -> None:
        """Move past the current item (report it reached); run DO items on the way."""
        with self._lock:
            reached = self.current
            self.reached.append(reached)
            self.link.send("mission_item_reached", reached)
            while True:
                self.current += 1
                if self.current >= len(self.mission):
                    self.current = len(self.mission) - 1
                    self.complete = True
                    self.events.append("mission complete")
                    return
                item = self.mission[self.current]
                if item.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
                    if item.param2 > 0:
                        self._commanded_speed = item.param2
                    continue
                return

    def _step(self, dt: float) -> None:
        cfg = self.config
        with self._lock:
            item = self.mission[self.current]
            target, alt = self._nav_position(item)
            if self._prev_wp is None:
                self._prev_wp = self._pos.copy()
            prev = self._prev_wp
        # L1-style guidance: aim at a point a lookahead distance ahead along the segment.
        lookahead = max(4.0 * self._speed, 300.0)
        seg = target - prev
        seg_len = float(np.hypot(*seg))
        to_target = target - self._pos
        dist = float(np.hypot(*to_target))
        if seg_len > 1e-6:
            u = seg / seg_len
            along = float(np.dot(self._pos - prev, u))
            aim = prev + u * min(max(along, 0.0) + lookahead, seg_len)
            if along + lookahead >= seg_len:
                aim = target
        else:
            along, aim = 0.0, target
        desired = math.atan2(aim[1] - self._pos[1], aim[0] - self._pos[0])
        error = math.atan2(math.sin(desired - self._heading), math.cos(desired - self._heading))
        max_rate = GRAVITY_M_S2 * math.tan(math.radians(cfg.max_bank_deg)) / max(self._speed, 1.0)
        rate = max(-max_rate, min(max_rate, error / max(dt, 1e-3) * 0.5))
        self._bank = math.atan(rate * self._speed / GRAVITY_M_S2)
        self._heading += rate * dt
        dv = self._commanded_speed - self._speed
        self._speed += max(-cfg.max_accel_m_s2 * dt, min(cfg.max_accel_m_s2 * dt, dv))
        self._pos = self._pos + self._speed * dt * np.array(
            [math.cos(self._heading), math.sin(self._heading)]
        )
        self._alt_m = alt
        self._sim_t += dt
        acceptance = max(item.param2, self._speed * dt)
        passed = seg_len > 1e-6 and along >= seg_len
        if dist <= acceptance or passed:
            with self._lock:
                self._prev_wp = target
            self._advance()

    def _fly(self) -> None:
        cfg = self.config
        next_record = 0.0
        wall_step = cfg.sim_step_s / cfg.time_scale
        while not self._stop.is_set():
            if not self.flying or self.complete:
                self._stop.wait(0.02)
                continue
            started = time.monotonic()
            self._step(cfg.sim_step_s)
            if self._sim_t + 1e-9 >= next_record:
                self._record()
                next_record += 1.0
            if self.complete:
                self._record()
            spare = wall_step - (time.monotonic() - started)
            if spare > 0:
                self._stop.wait(spare)

    def _geodetic(self) -> tuple[float, float, float]:
        assert self._home is not None
        geo = local_to_geodetic(self._home, self._pos[0] / 1000.0, self._pos[1] / 1000.0)
        return float(geo.lat_deg), float(geo.lon_deg), float(self._alt_m)

    def _record(self) -> None:
        lat, lon, alt = self._geodetic()
        v = self._speed
        self.track.append(
            FlownSample(
                self._sim_t, lat, lon, alt, v * math.cos(self._heading), v * math.sin(self._heading)
            )
        )

    def track_json(self) -> dict[str, Any]:
        """Return the recorded track as a JSON-able document."""
        return {
            "autopilot": self.config.autopilot,
            "time_scale": self.config.time_scale,
            "reached": list(self.reached),
            "complete": self.complete,
            "samples": [sample.__dict__ for sample in self.track],
        }

    def write_track(self, path: Path) -> None:
        """Write :meth:`track_json` to ``path``."""
        path.write_text(json.dumps(self.track_json()) + "\n", encoding="utf-8")

    # -- telemetry -------------------------------------------------------------------------------
    def _send_mission_current(self) -> None:
        state = (
            mavlink.MISSION_STATE_COMPLETE if self.complete
            else mavlink.MISSION_STATE_ACTIVE if self.flying
            else mavlink.MISSION_STATE_NOT_STARTED if self.mission
            else mavlink.MISSION_STATE_NO_MISSION
        )  # fmt: skip
        self.link.send("mission_current", self.current, len(self.mission), state)

    def _telemetry(self) -> None:
        period = 0.1  # 10 Hz ATTITUDE, 5 Hz GLOBAL_POSITION_INT, 2 Hz VFR_HUD, 1 Hz MISSION_CURRENT
        tick = 0
        boot = time.monotonic()
        while not self._stop.wait(period):
            tick += 1
            try:
                self._publish(tick, int((time.monotonic() - boot) * 1000) & 0xFFFFFFFF)
            except OSError:
                pass  # udpin before the peer is known

    def _publish(self, tick: int, ms: int) -> None:
        if self._home is None:
            if tick % 10 == 0 and self.mission:
                self._send_mission_current()
            return
        heading = self._heading % (2 * math.pi)
        self.link.send("attitude", ms, self._bank, 0.0, heading, 0.0, 0.0, 0.0)
        if tick % 2 == 0:
            lat, lon, alt = self._geodetic()
            vn, ve = self._speed * math.cos(self._heading), self._speed * math.sin(self._heading)
            self.link.send(
                "global_position_int", ms, int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                int(alt * 1000), int(vn * 100), int(ve * 100), 0,
                int(math.degrees(heading) * 100) % 36000,
            )  # fmt: skip
        if tick % 5 == 0:
            self.link.send(
                "vfr_hud", self._speed, self._speed, int(math.degrees(heading)) % 360, 50,
                self._alt_m, 0.0,
            )  # fmt: skip
        if tick % 10 == 0:
            self._send_mission_current()
