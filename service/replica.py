"""One replica among those sharing a store: its heartbeat, and the take-over of stopped ones.

A replica beats every ``stale_after_s / 5`` seconds. One silent for ``stale_after_s`` (killed,
cut off) is taken for dead: its running jobs are queued again (or failed after
:data:`~service.store.MAX_ATTEMPTS` starts), its uploads failed and its live missions followed
here. A replica that stops cleanly leaves at once, so its work is taken without the wait.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from service.store import STORE_ERRORS, Recovery, Store

log = logging.getLogger("lowobs.replica")


def log_recovery(recovery: Recovery) -> None:
    """Log what a recovery took over, a line per job and upload."""
    for job_id in recovery.requeued:
        log.warning("job re-queued: its replica stopped", extra={"job_id": job_id})
    for job_id in recovery.failed:
        log.warning("job failed: interrupted too often", extra={"job_id": job_id})
    for upload_id in recovery.uploads_failed:
        log.warning("upload failed: its replica stopped", extra={"upload_id": upload_id})


class Replica:
    """Beats in the store and, on a shared one, takes over dead replicas' work as it goes.

    Start with :meth:`join` then :meth:`start`; at shutdown :meth:`stop_taking_over` first (it
    still beats, so nobody takes its running jobs while it stops them) and :meth:`leave` last.

    Parameters
    ----------
    store
        The store this replica shares (its ``replica_id`` is this replica's).
    stale_after_s
        Silence after which another replica is taken for dead.
    take_over_live
        Called after each beat on a shared store, to follow the live missions of dead replicas.
    """

    def __init__(
        self, store: Store, stale_after_s: float, take_over_live: Callable[[], object]
    ) -> None:
        self.store = store
        self.stale_after_s = stale_after_s
        self.take_over_live = take_over_live
        self._stop = threading.Event()
        self._taking_over = True
        self._thread = threading.Thread(target=self._loop, name="replica", daemon=True)

    @property
    def id(self) -> str:
        """Return this replica's id in the store."""
        return self.store.replica_id

    def join(self) -> Recovery:
        """Beat once and take over what stopped replicas left: the start of this replica.

        On a store of its own (SQLite) everything another process left running is taken, as
        that process is gone; on a shared one only the work of replicas gone or silent.
        """
        self.store.heartbeat()
        recovery = self.store.recover(self.stale_after_s if self.store.shared else 0.0)
        log_recovery(recovery)
        return recovery

    def start(self) -> None:
        """Beat (and take over) in a thread until :meth:`stop`."""
        self._thread.start()

    def stop_taking_over(self) -> None:
        """Keep beating but take nothing more over: this replica is shutting down."""
        self._taking_over = False

    def leave(self) -> None:
        """Stop beating and leave: what this replica left running is taken over at once."""
        self._taking_over = False
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        try:
            self.store.leave()
        except STORE_ERRORS as exc:  # it will be taken for dead after stale_after_s instead
            log.error("could not leave the store: %s", exc)

    def _loop(self) -> None:
        while not self._stop.wait(self.stale_after_s / 5):
            try:
                self.store.heartbeat()
                if self.store.shared and self._taking_over:
                    log_recovery(self.store.recover(self.stale_after_s))
                    self.take_over_live()
            except STORE_ERRORS as exc:  # beat again next time; silence long enough = dead
                log.error("heartbeat failed: %s", exc)
