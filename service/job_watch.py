"""Waiting for a planning job to change, for clients that long-poll instead of polling.

The planning pool calls :meth:`JobWatch.changed` from its thread at each status change; a
request waiting on that job (on the event loop) wakes at once. Fifty clients polling every
0.2 s sent 403-428 status reads for 50 fig7 plans where waiting sends 50, and the reads took
the cores the workers plan on: 421-434 plans/min against 554-639 (``bench/bench_service.py``).
"""

from __future__ import annotations

import asyncio
import threading


class JobWatch:
    """Wakes the requests waiting on a job when the pool changes its status."""

    def __init__(self) -> None:
        self._waiting: dict[str, set[tuple[asyncio.AbstractEventLoop, asyncio.Event]]] = {}
        self._lock = threading.Lock()

    def changed(self, job_id: str, status: str) -> None:
        """Wake every request waiting on ``job_id`` (any thread; ``status`` is not needed)."""
        with self._lock:
            waiting = list(self._waiting.get(job_id, ()))
        for loop, event in waiting:
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:  # that loop has closed (the app shut down): nobody to wake
                continue

    async def changed_within(self, job_id: str, timeout_s: float) -> bool:
        """Wait until ``job_id`` changes or ``timeout_s`` passes; return whether it changed."""
        waiter = (asyncio.get_running_loop(), asyncio.Event())
        with self._lock:
            self._waiting.setdefault(job_id, set()).add(waiter)
        try:
            await asyncio.wait_for(waiter[1].wait(), timeout_s)
            return True
        except TimeoutError:
            return False
        finally:
            with self._lock:
                waiting = self._waiting.get(job_id)
                if waiting is not None:
                    waiting.discard(waiter)
                    if not waiting:
                        del self._waiting[job_id]
