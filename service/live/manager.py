"""The service's live missions: started, taken up again after a restart, updated, stopped.

:class:`LiveMissions` keeps one :class:`service.live.runner.MissionRunner` per mission it
follows (one thread per vehicle, at most one mission per vehicle) and its event log. Updates are
checked against the plan in force when they are posted, written to the store before they are
acknowledged, and queued for the mission's runner.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from planner.document import PlanDocument
from planner.updates import MissionUpdate, UpdateError
from service.live.events import EventLog
from service.live.runner import LiveRequest, MissionRunner
from service.store import LiveMissionRecord, Store


class LiveMissionError(Exception):
    """A live-mission request that cannot be done now; ``status`` is the HTTP status it means."""

    def __init__(self, message: str, status: int) -> None:
        super().__init__(message)
        self.status = status


class LiveMissions:
    """Every live mission of the service: started, recovered after a restart, stopped.

    Parameters
    ----------
    store
        Where missions, updates and flown tracks are recorded.
    key_for
        The signing key for a connection (from the settings), never stored.
    """

    def __init__(self, store: Store, key_for: Callable[[str], bytes | None]) -> None:
        self.store, self.key_for = store, key_for
        self._runners: dict[str, MissionRunner] = {}
        self._events: dict[str, EventLog] = {}
        self._lock = threading.Lock()

    def _request_of(self, record: LiveMissionRecord) -> LiveRequest:
        return LiveRequest(**record.request, key=self.key_for(record.request["connection"]))

    def _launch(self, record: LiveMissionRecord) -> MissionRunner:
        events = self._events.setdefault(record.id, EventLog())
        runner = MissionRunner(self.store, record, self._request_of(record), events, self._ended)
        self._runners[record.id] = runner
        runner.start()
        return runner

    def _ended(self, mission_id: str) -> None:
        with self._lock:
            self._runners.pop(mission_id, None)

    def _follower_of(self, connection: str) -> str | None:
        """Return the id of the runner following ``connection`` (the caller holds the lock)."""
        return next(
            (i for i, r in self._runners.items() if r.request.connection == connection), None
        )

    def active_on(self, connection: str) -> str | None:
        """Return the id of the live mission following ``connection``, if any."""
        with self._lock:
            return self._follower_of(connection)

    def start(self, job_id: str, plan: PlanDocument, request: LiveRequest) -> LiveMissionRecord:
        """Record a live mission of ``plan`` and start it (upload, verify, start, follow).

        Raises
        ------
        LiveMissionError
            409 while another live mission follows the same vehicle.
        """
        with self._lock:
            running = self._follower_of(request.connection)
            if running is not None:
                raise LiveMissionError(
                    f"connection: {request.connection!r} is followed by live mission "
                    f"{running!r}; stop it first (DELETE /v1/missions/{running})", 409,
                )  # fmt: skip
            record = self.store.create_live_mission(
                job_id, request.to_json(), plan.model_dump(mode="json")
            )
            self._launch(record)
        return record

    def recover(self, stale_after_s: float = 0.0) -> list[str]:
        """Follow every mission a stopped replica was following; return their ids.

        The missions are claimed in the store first (one statement), so of two replicas taking
        over at once each mission is followed by one.

        Parameters
        ----------
        stale_after_s
            Silence after which another replica is taken for dead (0: every other one is, as
            on a store of one process's own).
        """
        with self._lock:
            records = self.store.claim_live_missions(stale_after_s)
            for record in records:
                if record.in_force is None:  # died before its first upload was verified
                    self.store.update_live_mission(
                        record.id, status="failed", finished_at=time.time(),
                        error="interrupted by a service restart before the mission was "
                        "verified on the vehicle; read its mission back before flying",
                    )  # fmt: skip
                    continue
                record.status = "reconnecting"
                self._launch(record)
        return [r.id for r in records if r.in_force is not None]

    def runner(self, mission_id: str) -> MissionRunner | None:
        """Return the runner following ``mission_id`` (None when it is not followed)."""
        with self._lock:
            return self._runners.get(mission_id)

    def state_of(self, mission_id: str) -> dict[str, Any] | None:
        """Return the state of a followed mission as of now (the store's is up to FLUSH_S old)."""
        runner = self.runner(mission_id)
        return None if runner is None else runner.state

    def events(self, mission_id: str) -> EventLog | None:
        """Return a mission's event log (None when this process has not followed it)."""
        with self._lock:
            return self._events.get(mission_id)

    def post_update(self, mission_id: str, update: MissionUpdate) -> str:
        """Check ``update`` against the plan in force, record it and queue it; return its id.

        Raises
        ------
        LiveMissionError
            404 for no such mission, 409 when it is not followed now, 422 for an update that
            cannot apply (naming the field).
        """
        runner = self.runner(mission_id)
        if runner is None:
            record = self.store.get_live_mission(mission_id)
            if record is None:
                raise LiveMissionError(f"mission_id: no live mission {mission_id!r}", 404)
            raise LiveMissionError(
                f"mission {mission_id}: status is {record.status!r}, not followed: updates "
                "need a mission the service follows",
                409,
            )
        try:
            runner.check_update(update)
        except UpdateError as exc:
            raise LiveMissionError(str(exc), 422) from exc
        body = update.model_dump(mode="json", exclude_defaults=True)
        stored = self.store.create_live_update(mission_id, body)
        runner.events.publish("update", {"id": stored.id, "update": body})
        runner.updates.put((stored.id, update, time.monotonic()))
        return stored.id

    def stop(self, mission_id: str) -> LiveMissionRecord:
        """Stop following a mission (the vehicle keeps flying what it holds).

        Raises
        ------
        LiveMissionError
            404 for no such mission.
        """
        runner = self.runner(mission_id)
        if runner is not None:
            runner.stop()
        record = self.store.get_live_mission(mission_id)
        if record is None:
            raise LiveMissionError(f"mission_id: no live mission {mission_id!r}", 404)
        return record

    def shutdown(self) -> None:
        """Stop following every mission, leaving them to be recovered by the next process.

        Their status stays as it is in the store (flying), so that the next start reconnects.
        """
        with self._lock:
            runners = list(self._runners.values())
        for runner in runners:
            runner.detach()
