"""A live mission's events, numbered, for the ground stations that follow it.

Kinds: ``state`` (telemetry summary), ``upload_progress`` (stage, items done and in all, as the
first upload goes), ``upload``, ``update``, ``replan``, ``status``, ``warning``.
A subscriber reads what came after the last id it saw, so one that reconnects with
``Last-Event-ID`` misses nothing still kept.
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass
from typing import Any

#: Events kept per mission for subscribers that reconnect (Last-Event-ID).
EVENTS_KEPT = 2000


@dataclass(frozen=True)
class Event:
    """One event of a live mission: ``kind`` is state, replan, update, status or warning."""

    id: int
    kind: str
    data: dict[str, Any]


class EventLog:
    """A mission's recent events, numbered; subscribers read what came after the id they saw."""

    def __init__(self, kept: int = EVENTS_KEPT) -> None:
        self._events: deque[Event] = deque(maxlen=kept)
        self._next = 1
        self._lock = threading.Lock()
        self.closed = False

    def publish(self, kind: str, data: dict[str, Any]) -> None:
        """Add an event."""
        with self._lock:
            self._events.append(Event(self._next, kind, data))
            self._next += 1

    def after(self, last_id: int) -> list[Event]:
        """Return the events after ``last_id`` still kept, oldest first."""
        with self._lock:
            return [e for e in self._events if e.id > last_id]
