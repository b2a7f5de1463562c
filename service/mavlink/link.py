"""One MAVLink 2 link over pymavlink: connection strings, signing, heartbeats, typed timeouts.

Both the uploader and the mock vehicle talk through :class:`MavlinkLink`, so the two facts that
bite live in one place each: MAVLINK20 must be set before mavutil is imported
(:mod:`service.mavlink.dialect`), and ``recv_match`` returns None on timeout instead of raising;
:meth:`MavlinkLink.recv` turns that into :class:`LinkTimeoutError`.
"""

from __future__ import annotations

import hashlib
import math
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from service.mavlink.connection import DEFAULT_SERIAL_BAUD, Connection, ConnectionStringError
from service.mavlink.dialect import mavlink, mavutil

__all__ = [
    "DEFAULT_SERIAL_BAUD", "Connection", "ConnectionStringError", "Heartbeat", "LinkTimeoutError",
    "MavlinkError", "MavlinkLink", "check_connection_string", "signing_key",
]  # fmt: skip

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER


class MavlinkError(Exception):
    """Base of every error raised by the MAVLink side of lowobs."""


class LinkTimeoutError(MavlinkError):
    """Nothing of the awaited kind arrived in time (pymavlink's ``recv_match`` gave None)."""

    def __init__(self, awaited: Sequence[str], timeout_s: float) -> None:
        super().__init__(f"timeout: no {'/'.join(awaited)} within {timeout_s:.3g} s")
        self.awaited = tuple(awaited)
        self.timeout_s = timeout_s


def check_connection_string(connection: str) -> str:
    """Return the normal form of ``connection`` if lowobs opens it (:class:`Connection`).

    Raises
    ------
    ConnectionStringError
        Naming the value (cut short) and what was expected; a serial device must exist.
    """
    return str(Connection.parse(connection).require_device())


def signing_key(passphrase: str) -> bytes:
    """Return the 32-byte MAVLink 2 signing key of a passphrase (SHA-256, as MAVProxy does)."""
    if not passphrase:
        raise ValueError("signing passphrase: got an empty string, expected a shared secret")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


class _SnapshotSet(set[Any]):
    """A set that iterates over a copy of itself.

    A udpin connection's ``clients`` gains a peer in ``recv()`` (the reading thread) while
    ``write()`` (a sending thread) loops over it: "Set changed size during iteration", seen with
    the mock's telemetry when a second ground station connected. ``set.copy`` runs in C under the
    GIL, so each write sees one consistent set of peers.
    """

    def __iter__(self) -> Iterator[Any]:
        return iter(self.copy())


@dataclass(frozen=True)
class Heartbeat:
    """What a link announces at 1 Hz."""

    mav_type: int = mavlink.MAV_TYPE_GCS
    autopilot: int = mavlink.MAV_AUTOPILOT_INVALID
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = mavlink.MAV_STATE_ACTIVE


class MavlinkLink:
    """A pymavlink connection with a send lock, a heartbeat thread and typed receive timeouts.

    Parameters
    ----------
    connection
        pymavlink connection string (checked by :func:`check_connection_string`).
    source_system, source_component
        Our MAVLink ids.
    key
        MAVLink 2 signing key (32 bytes): outgoing messages are signed and unsigned incoming ones
        are dropped. None: no signing.
    heartbeat
        What to announce at 1 Hz (None: no heartbeats).
    """

    def __init__(
        self,
        connection: str,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = GCS_COMPONENT_ID,
        key: bytes | None = None,
        heartbeat: Heartbeat | None = Heartbeat(),
    ) -> None:
        parsed = Connection.parse(connection).require_device()
        self._parsed = parsed
        self._pinned = False
        self.connection = str(parsed)
        # pymavlink gets only what was rebuilt from the parsed form, never the caller's string.
        self._conn: Any = mavutil.mavlink_connection(
            parsed.device if parsed.kind == "serial" else self.connection,
            baud=parsed.baud,
            source_system=source_system,
            source_component=source_component,
            dialect="ardupilotmega",
            autoreconnect=True,
        )
        if parsed.kind == "udpout":
            # A connected UDP socket is bound to the interface that reaches the vehicle (not
            # 0.0.0.0) and the kernel drops datagrams from any other address: forged replies
            # sent to the upload's port never reach pymavlink.
            self._conn.port.connect((parsed.host, parsed.port))
        if isinstance(getattr(self._conn, "clients", None), set):
            # udpin: pymavlink's write() iterates the peers the reading thread adds to.
            self._conn.clients = _SnapshotSet(self._conn.clients)
        if key is not None:
            if len(key) != 32:
                raise ValueError(f"key: got {len(key)} bytes, expected a 32-byte signing key")
            self._conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None)
        self._send_lock = threading.Lock()
        self._recv_lock = threading.Lock()
        self.target_system = 0
        self.target_component = 0
        self.last_heard = -math.inf
        #: Called with every message heard from the target, whoever is receiving (the state
        #: watcher folds telemetry in through a mission upload on the same link).
        self.on_message: Callable[[Any], None] | None = None
        self._heartbeat = heartbeat
        self._closed = threading.Event()
        self._thread: threading.Thread | None = None
        if heartbeat is not None:
            self._thread = threading.Thread(target=self._beat, name="heartbeat", daemon=True)
            self._thread.start()

    @property
    def mav(self) -> Any:
        """Pymavlink's MAVLink object (for encoding); send through :meth:`send`."""
        return self._conn.mav

    def send(self, name: str, *args: Any) -> None:
        """Send message ``name`` (pymavlink's ``<name>_send`` arguments), one writer at a time."""
        with self._send_lock:
            getattr(self._conn.mav, f"{name}_send")(*args)

    def send_message(self, message: Any) -> None:
        """Send an already built pymavlink message."""
        with self._send_lock:
            self._conn.mav.send(message)

    def _beat(self) -> None:
        while not self._closed.is_set():
            hb = self._heartbeat  # read each beat: set_heartbeat changes what is announced
            assert hb is not None
            try:
                self.send(
                    "heartbeat", hb.mav_type, hb.autopilot, hb.base_mode, hb.custom_mode,
                    hb.system_status,
                )  # fmt: skip
            except OSError:
                pass  # a udpin link cannot send before it has heard its peer
            self._closed.wait(1.0)

    def set_heartbeat(self, heartbeat: Heartbeat) -> None:
        """Change what the heartbeat announces (mode changes)."""
        self._heartbeat = heartbeat

    def recv(self, types: Sequence[str], timeout_s: float) -> Any:
        """Return the next message of one of ``types`` addressed to us.

        Messages carrying a target system other than ours (or 0, broadcast) are skipped, and so
        are messages from systems other than :attr:`target_system` once it is set. Every message
        from the target, of any type, refreshes :attr:`last_heard`.

        Raises
        ------
        LinkTimeoutError
            When nothing matching arrived within ``timeout_s``.
        """
        deadline = time.monotonic() + timeout_s
        own = self._conn.source_system
        wanted = set(types)
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise LinkTimeoutError(types, timeout_s)
            with self._recv_lock:
                msg = self._conn.recv_match(blocking=True, timeout=remaining)
            if msg is None:
                raise LinkTimeoutError(types, timeout_s)
            if msg.get_type() == "BAD_DATA":
                continue
            source = msg.get_srcSystem()
            if self.target_system and source != self.target_system:
                continue
            if source != own:
                self.last_heard = time.monotonic()
                if self.on_message is not None:
                    self.on_message(msg)
            if msg.get_type() not in wanted:
                continue
            if getattr(msg, "target_system", 0) not in (0, own):
                continue
            return msg

    def silent_for_s(self) -> float:
        """Seconds since anything was heard from the target (inf if never)."""
        return time.monotonic() - self.last_heard

    def wait_heartbeat(self, timeout_s: float = 5.0) -> Any:
        """Wait for the peer's heartbeat and take its system and component as the target.

        pymavlink's own ``wait_heartbeat`` leaves the target component at 0 (docs/facts.md), so the
        ids come from the message itself.
        """
        own = self._conn.source_system
        deadline = time.monotonic() + timeout_s
        while True:
            msg = self.recv(["HEARTBEAT"], max(deadline - time.monotonic(), 1e-3))
            if msg.get_srcSystem() != own:
                self.target_system = msg.get_srcSystem()
                self.target_component = msg.get_srcComponent()
                self._pin_peer()
                return msg

    def _pin_peer(self) -> None:
        """On a ground station's ``udpin`` link, from now on hear only the vehicle's address.

        A listening UDP socket takes datagrams from anyone; once the vehicle has been heard it
        is connected to that one peer, so a host that sends to the port later is dropped by the
        kernel. Two peers already heard leave no way to tell the vehicle: that is an error.
        """
        if self._parsed.kind != "udpin" or self._heartbeat is None:
            return
        if self._heartbeat.mav_type != mavlink.MAV_TYPE_GCS or self._pinned:
            return  # the mock vehicle's udpin serves every ground station
        peers = list(self._conn.clients)
        if len(peers) != 1:
            raise MavlinkError(
                f"connection: {len(peers)} peers sent to {self.connection} before the vehicle's "
                f"heartbeat ({sorted(peers)[:4]}); expected only the vehicle's"
            )
        self._conn.port.connect(peers[0])
        self._pinned = True

    def close(self) -> None:
        """Stop the heartbeat and close the connection."""
        self._closed.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._conn.close()

    def __enter__(self) -> MavlinkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
