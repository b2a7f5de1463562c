"""A loopback UDP relay that drops, duplicates and reorders datagrams at given rates, seeded.

Ground station (``udpout:127.0.0.1:<listen_port>``) <-> relay <-> vehicle (``udpin`` on
``vehicle_port``). Each direction draws from its own seeded generator, so a run is repeatable for
the same traffic. pymavlink sends one MAVLink packet per datagram, so each loss is a lost message.
"""

from __future__ import annotations

import random
import select
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass(frozen=True)
class LossModel:
    """Per-datagram probabilities (each direction independently)."""

    loss: float = 0.2
    duplicate: float = 0.05
    reorder: float = 0.05

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"{name}: got {value!r}, expected a probability in [0, 1)")


@dataclass
class RelayStats:
    """What the relay did to the traffic."""

    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    per_direction: dict[str, int] = field(default_factory=dict)


class LossyRelay:
    """Relay datagrams between a GCS and a vehicle on loopback, mangling them on the way.

    Parameters
    ----------
    vehicle_port
        Port the vehicle listens on (its ``udpin``).
    model
        Loss, duplication and reordering rates.
    seed
        Seed of both directions' generators.
    listen_port
        Port the GCS sends to (0: pick a free one; read :attr:`listen_port`).
    tamper
        Called on each datagram towards the vehicle, returns what to send instead: an attacker
        or a faulty radio that changes a message and re-signs its CRC (tests only).
    drop_down
        True for a datagram towards the ground station to lose: one reply lost exactly where a
        test wants it (tests only).
    """

    def __init__(
        self,
        vehicle_port: int,
        model: LossModel | None = None,
        seed: int = 0,
        listen_port: int = 0,
        tamper: Callable[[bytes], bytes] | None = None,
        drop_down: Callable[[bytes], bool] | None = None,
    ) -> None:
        self.model = model or LossModel()
        self.tamper, self.drop_down = tamper, drop_down
        self.stats = RelayStats()
        self._gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._gcs.bind(("127.0.0.1", listen_port))
        self.listen_port = int(self._gcs.getsockname()[1])
        self._vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle.bind(("127.0.0.1", 0))
        self._vehicle_addr = ("127.0.0.1", vehicle_port)
        self._gcs_addr: tuple[str, int] | None = None
        self._rng = {"up": random.Random(seed), "down": random.Random(seed + 1_000_003)}
        self._held: dict[str, bytes | None] = {"up": None, "down": None}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)

    def start(self) -> LossyRelay:
        """Start relaying."""
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop relaying and close the sockets."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._gcs.close()
        self._vehicle.close()

    def __enter__(self) -> LossyRelay:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _forward(self, direction: str, data: bytes) -> None:
        rng, model = self._rng[direction], self.model
        out, addr = (
            (self._vehicle, self._vehicle_addr)
            if direction == "up"
            else (self._gcs, self._gcs_addr)
        )
        if addr is None:
            return
        if rng.random() < model.loss:
            self.stats.dropped += 1
            return
        copies = 2 if rng.random() < model.duplicate else 1
        self.stats.duplicated += copies - 1
        held = self._held[direction]
        if held is None and rng.random() < model.reorder:
            self._held[direction] = data  # goes out after the next datagram
            self.stats.reordered += 1
            return
        for _ in range(copies):
            out.sendto(data, addr)
            self.stats.forwarded += 1
        if held is not None:
            out.sendto(held, addr)
            self.stats.forwarded += 1
            self._held[direction] = None
        self.stats.per_direction[direction] = self.stats.per_direction.get(direction, 0) + 1

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self._gcs, self._vehicle], [], [], 0.05)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self._gcs:
                    self._gcs_addr = addr
                    self._forward("up", self.tamper(data) if self.tamper else data)
                elif self.drop_down is None or not self.drop_down(data):
                    self._forward("down", data)
