"""The store's queries, once, for every SQL database it runs on.

A dialect (:mod:`service.store.sqlite`, :mod:`service.store.postgres`) supplies how a statement
runs (its connection, its parameter marks, how JSON goes in) and the database's clock; the
statements here are written with ``?`` marks and ``{now}`` for that clock. Claims and take-overs
are single ``UPDATE ... WHERE <still claimable> RETURNING`` statements: the database's row locks
decide between two replicas racing for one row, not timing.
"""

from __future__ import annotations

import json
import socket
import time
import uuid
from abc import ABC, abstractmethod
from collections.abc import Sequence
from typing import Any, ClassVar, Literal

from service.store.records import (
    ACTIVE_LIVE_STATUSES,
    MAX_ATTEMPTS,
    BatchRecord,
    FlownRow,
    JobRecord,
    LiveMissionRecord,
    LiveUpdateRecord,
    Recovery,
    UploadRecord,
)

JSON_FIELDS = frozenset({
    "scenario", "progress", "result", "request", "outcome", "plan", "in_force", "state", "body",
    "record", "summary", "nominal_plan", "row",
})  # fmt: skip
#: The fields :meth:`SqlStore._update` may set, by table: column names go into the SQL text, so
#: only these may.
UPDATABLE = {
    "jobs": {"status", "scenario", "attempts", "started_at", "finished_at", "progress", "result",
             "error", "solver_output", "owner", "cancel_requested"},
    "uploads": {"status", "request", "finished_at", "outcome", "error", "progress"},
    "live_missions": {"status", "plan", "in_force", "state", "finished_at", "error"},
    "live_updates": {"status", "record"},
    "batches": {"status", "started_at", "finished_at", "progress", "summary", "nominal_plan",
                "error", "cancel_requested"},
}  # fmt: skip
_BOOLEAN_FIELDS = frozenset({"cancel_requested"})
_ACTIVE_LIVE = ", ".join(f"'{s}'" for s in sorted(ACTIVE_LIVE_STATUSES))


def new_replica_id() -> str:
    """Return an id for this process among the replicas sharing a store: host and a random part."""
    return f"{socket.gethostname()}-{uuid.uuid4().hex[:8]}"


def _dead_owner(table: str) -> str:
    """Return SQL that is true where ``table``'s owner stopped.

    That is: not this replica (mark 1), and gone or silent for longer than mark 2 seconds by the
    database's clock.
    """
    return (
        f"({table}.owner IS NULL OR ({table}.owner <> ? AND NOT EXISTS (SELECT 1 FROM replicas "
        f"WHERE replicas.id = {table}.owner AND replicas.heartbeat_at > {{now}} - ?)))"
    )


class SqlStore(ABC):
    """:class:`~service.store.records.Store` on a SQL database; a dialect subclasses it."""

    #: The database's clock, in seconds since 1970, as SQL.
    NOW_SQL: ClassVar[str]
    replica_id: str
    shared: bool

    # -- what a dialect supplies -----------------------------------------------------------------
    @abstractmethod
    def _run(self, sql: str, args: Sequence[Any] = ()) -> tuple[list[dict[str, Any]], int]:
        """Run one statement in its own transaction: (rows as dicts, rows changed)."""

    @abstractmethod
    def _run_many(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        """Run one statement for each of ``rows``, all in one transaction."""

    @abstractmethod
    def _json(self, value: Any) -> Any:
        """``value`` as this database takes it into a JSON column."""

    @abstractmethod
    def close(self) -> None:
        """Release the store's connections."""

    # -- helpers ---------------------------------------------------------------------------------
    def _sql(self, sql: str) -> str:
        return sql.replace("{now}", self.NOW_SQL)

    def _query(self, sql: str, *args: Any) -> list[dict[str, Any]]:
        rows, _ = self._run(self._sql(sql), args)
        for row in rows:
            for key in JSON_FIELDS & row.keys():
                if isinstance(row[key], str):
                    row[key] = json.loads(row[key])
            for key in _BOOLEAN_FIELDS & row.keys():
                row[key] = bool(row[key])
        return rows

    def _changed(self, sql: str, *args: Any) -> int:
        return self._run(self._sql(sql), args)[1]

    def _value(self, name: str, value: Any) -> Any:
        return self._json(value) if name in JSON_FIELDS and value is not None else value

    def _update(self, table: str, key: str, fields: dict[str, Any]) -> None:
        if not fields:
            return
        unknown = set(fields) - UPDATABLE[table]
        if unknown:
            raise ValueError(f"{table}: unknown field(s) {sorted(unknown)}")
        columns = ", ".join(f"{name} = ?" for name in fields)
        values = [self._value(name, v) for name, v in fields.items()]
        self._changed(f"UPDATE {table} SET {columns} WHERE id = ?", *values, key)

    # -- jobs ------------------------------------------------------------------------------------
    def create_job(self, scenario: dict[str, Any]) -> JobRecord:
        """Persist a new queued job (committed before this returns)."""
        job = JobRecord(uuid.uuid4().hex, "queued", scenario, time.time())
        self._changed(
            "INSERT INTO jobs (id, status, scenario, created_at) VALUES (?, ?, ?, ?)",
            job.id, job.status, self._json(scenario), job.created_at,
        )  # fmt: skip
        return job

    def get_job(self, job_id: str) -> JobRecord | None:
        """Return a job, or None."""
        rows = self._query("SELECT * FROM jobs WHERE id = ?", job_id)
        return JobRecord(**rows[0]) if rows else None

    def update_job(self, job_id: str, **fields: Any) -> None:
        """Change some fields of a job."""
        self._update("jobs", job_id, fields)

    def jobs_with_status(self, *statuses: str) -> list[JobRecord]:
        """Return the jobs in these states, oldest first."""
        marks = ", ".join("?" for _ in statuses)
        rows = self._query(
            f"SELECT * FROM jobs WHERE status IN ({marks}) ORDER BY created_at", *statuses
        )
        return [JobRecord(**row) for row in rows]

    def queued_job_ids(self, created_before: float) -> list[str]:
        """Return the ids of the jobs queued since before ``created_before``, oldest first."""
        rows = self._query(
            "SELECT id FROM jobs WHERE status = 'queued' AND created_at < ? ORDER BY created_at",
            created_before,
        )
        return [row["id"] for row in rows]

    def claim_job(self, job_id: str) -> JobRecord | None:
        """Make a queued job this replica's running job (one more attempt).

        Returns None when the job is not queued: another replica claimed it, or it was
        cancelled. Of two replicas claiming one job at once exactly one gets it.
        """
        rows = self._query(
            "UPDATE jobs SET status = 'running', owner = ?, started_at = ?, progress = ?, "
            "attempts = attempts + 1, cancel_requested = ? WHERE id = ? AND status = 'queued' "
            "RETURNING *",
            self.replica_id, time.time(), self._json({}), False, job_id,
        )  # fmt: skip
        return JobRecord(**rows[0]) if rows else None

    def release_job(self, job_id: str) -> bool:
        """Queue again a job running here whose worker died; False if it is not running here."""
        changed = self._changed(
            "UPDATE jobs SET status = 'queued', owner = NULL, progress = ? "
            "WHERE id = ? AND status = 'running' AND owner = ?",
            self._json({}), job_id, self.replica_id,
        )  # fmt: skip
        return bool(changed)

    def finish_job(
        self, job_id: str, status: str, result: dict[str, Any] | None, error: str | None
    ) -> bool:
        """End a job that is queued, or running here; False if it is neither.

        A job this replica was running but another one took over (this replica's heartbeat went
        stale) is left to the one now running it.
        """
        return bool(
            self._changed(
                "UPDATE jobs SET status = ?, finished_at = ?, result = ?, error = ? WHERE id = ? "
                "AND (status = 'queued' OR (status = 'running' AND owner = ?))",
                status,
                time.time(),
                self._value("result", result),
                error,
                job_id,
                self.replica_id,
            )
        )

    def cancel_job(self, job_id: str) -> Literal["cancelled", "requested"] | None:
        """Cancel a queued job, or flag a running one for the replica running it.

        Returns ``"cancelled"`` (it was queued: now cancelled), ``"requested"`` (it runs: its
        replica stops it at its next look) or None (it is neither).
        """
        return self._cancel("jobs", job_id)

    def _cancel(self, table: str, key: str) -> Literal["cancelled", "requested"] | None:
        """Cancel a queued row of ``table`` (jobs, batches), or flag a running one."""
        if self._changed(
            f"UPDATE {table} SET status = 'cancelled', finished_at = ?, error = ? "
            "WHERE id = ? AND status = 'queued'",
            time.time(), "cancelled before it started", key,
        ):  # fmt: skip
            return "cancelled"
        if self._changed(
            f"UPDATE {table} SET cancel_requested = ? WHERE id = ? AND status = 'running'",
            True, key,
        ):  # fmt: skip
            return "requested"
        return None

    def cancel_requests(self) -> list[str]:
        """Return the ids of this replica's running jobs that a cancel was asked for."""
        rows = self._query(
            "SELECT id FROM jobs WHERE status = 'running' AND owner = ? AND cancel_requested = ?",
            self.replica_id, True,
        )  # fmt: skip
        return [row["id"] for row in rows]

    # -- uploads ---------------------------------------------------------------------------------
    def create_upload(self, job_id: str, request: dict[str, Any]) -> UploadRecord:
        """Persist a new queued upload, owned by this replica."""
        upload = UploadRecord(
            uuid.uuid4().hex, job_id, "queued", request, time.time(), owner=self.replica_id
        )
        self._changed(
            "INSERT INTO uploads (id, job_id, status, request, created_at, owner) "
            "VALUES (?, ?, ?, ?, ?, ?)",
            upload.id, job_id, upload.status, self._json(request), upload.created_at,
            upload.owner,
        )  # fmt: skip
        return upload

    def get_upload(self, upload_id: str) -> UploadRecord | None:
        """Return an upload, or None."""
        rows = self._query("SELECT * FROM uploads WHERE id = ?", upload_id)
        return UploadRecord(**rows[0]) if rows else None

    def update_upload(self, upload_id: str, **fields: Any) -> None:
        """Change some fields of an upload."""
        self._update("uploads", upload_id, fields)

    def uploads_of(self, job_id: str) -> list[UploadRecord]:
        """Return a job's uploads, oldest first."""
        rows = self._query("SELECT * FROM uploads WHERE job_id = ? ORDER BY created_at", job_id)
        return [UploadRecord(**row) for row in rows]

    # -- live missions ---------------------------------------------------------------------------
    def create_live_mission(
        self, job_id: str, request: dict[str, Any], plan: dict[str, Any]
    ) -> LiveMissionRecord:
        """Persist a new live mission (status ``starting``), followed by this replica."""
        mission = LiveMissionRecord(
            uuid.uuid4().hex, job_id, "starting", request, time.time(), plan,
            owner=self.replica_id,
        )  # fmt: skip
        self._changed(
            "INSERT INTO live_missions (id, job_id, status, request, created_at, plan, owner) "
            "VALUES (?, ?, ?, ?, ?, ?, ?)",
            mission.id, job_id, mission.status, self._json(request), mission.created_at,
            self._json(plan), mission.owner,
        )  # fmt: skip
        return mission

    def get_live_mission(self, mission_id: str) -> LiveMissionRecord | None:
        """Return a live mission, or None."""
        rows = self._query("SELECT * FROM live_missions WHERE id = ?", mission_id)
        return LiveMissionRecord(**rows[0]) if rows else None

    def update_live_mission(self, mission_id: str, **fields: Any) -> None:
        """Change some fields of a live mission."""
        self._update("live_missions", mission_id, fields)

    def live_missions_with_status(self, *statuses: str) -> list[LiveMissionRecord]:
        """Return the live missions in these states, oldest first."""
        marks = ", ".join("?" for _ in statuses)
        rows = self._query(
            f"SELECT * FROM live_missions WHERE status IN ({marks}) ORDER BY created_at",
            *statuses,
        )
        return [LiveMissionRecord(**row) for row in rows]

    def claim_live_missions(self, stale_after_s: float) -> list[LiveMissionRecord]:
        """Make the active live missions of stopped replicas this replica's; return them."""
        rows = self._query(
            f"UPDATE live_missions SET owner = ? WHERE status IN ({_ACTIVE_LIVE}) AND "
            f"{_dead_owner('live_missions')} RETURNING *",
            self.replica_id, self.replica_id, stale_after_s,
        )  # fmt: skip
        return sorted((LiveMissionRecord(**row) for row in rows), key=lambda m: m.created_at)

    def create_live_update(self, mission_id: str, body: dict[str, Any]) -> LiveUpdateRecord:
        """Persist a new update (status ``queued``; committed before this returns)."""
        update = LiveUpdateRecord(uuid.uuid4().hex, mission_id, "queued", body, time.time())
        self._changed(
            "INSERT INTO live_updates (id, mission_id, status, body, created_at) "
            "VALUES (?, ?, ?, ?, ?)",
            update.id, mission_id, update.status, self._json(body), update.created_at,
        )  # fmt: skip
        return update

    def update_live_update(self, update_id: str, **fields: Any) -> None:
        """Change some fields of an update."""
        self._update("live_updates", update_id, fields)

    def live_updates_of(self, mission_id: str) -> list[LiveUpdateRecord]:
        """Return a live mission's updates, oldest first."""
        rows = self._query(
            "SELECT * FROM live_updates WHERE mission_id = ? ORDER BY created_at", mission_id
        )
        return [LiveUpdateRecord(**row) for row in rows]

    def append_flown(self, mission_id: str, rows: list[FlownRow]) -> None:
        """Append flown positions to a live mission's track (numbered after the last one).

        Only the replica following the mission appends to its track, so the number read first
        is not raced.
        """
        if not rows:
            return
        (last,) = self._query(
            "SELECT COALESCE(MAX(n), -1) AS n FROM live_flown WHERE mission_id = ?", mission_id
        )
        first = int(last["n"]) + 1
        self._run_many(
            "INSERT INTO live_flown VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [(mission_id, first + i, *row) for i, row in enumerate(rows)],
        )

    def flown_of(self, mission_id: str) -> list[FlownRow]:
        """Return a live mission's flown positions, in the order heard."""
        rows = self._query(
            "SELECT time, plan_time_s, north_km, east_km, velocity_north_km_s, "
            "velocity_east_km_s, current_seq, vehicle_time_s FROM live_flown "
            "WHERE mission_id = ? ORDER BY n",
            mission_id,
        )
        return [tuple(row.values()) for row in rows]

    # -- batch studies ---------------------------------------------------------------------------
    def create_batch(self, request: dict[str, Any]) -> BatchRecord:
        """Persist a new queued batch (committed before this returns)."""
        batch = BatchRecord(uuid.uuid4().hex, "queued", request, time.time())
        self._changed(
            "INSERT INTO batches (id, status, request, created_at) VALUES (?, ?, ?, ?)",
            batch.id, batch.status, self._json(request), batch.created_at,
        )  # fmt: skip
        return batch

    def get_batch(self, batch_id: str) -> BatchRecord | None:
        """Return a batch, or None."""
        rows = self._query("SELECT * FROM batches WHERE id = ?", batch_id)
        return BatchRecord(**rows[0]) if rows else None

    def update_batch(self, batch_id: str, **fields: Any) -> None:
        """Change some fields of a batch."""
        self._update("batches", batch_id, fields)

    def batches_with_status(self, *statuses: str) -> list[BatchRecord]:
        """Return the batches in these states, oldest first."""
        marks = ", ".join("?" for _ in statuses)
        rows = self._query(
            f"SELECT * FROM batches WHERE status IN ({marks}) ORDER BY created_at", *statuses
        )
        return [BatchRecord(**row) for row in rows]

    def claim_batch(self, batch_id: str) -> BatchRecord | None:
        """Make a queued batch this replica's running one (of two claims at once, one wins)."""
        rows = self._query(
            "UPDATE batches SET status = 'running', owner = ?, "
            "started_at = COALESCE(started_at, ?) WHERE id = ? AND status = 'queued' RETURNING *",
            self.replica_id, time.time(), batch_id,
        )  # fmt: skip
        return BatchRecord(**rows[0]) if rows else None

    def cancel_batch(self, batch_id: str) -> Literal["cancelled", "requested"] | None:
        """Cancel a queued batch, or flag a running one for the replica running it."""
        return self._cancel("batches", batch_id)

    def add_batch_row(self, batch_id: str, variant: int, row: dict[str, Any]) -> None:
        """Keep one planned variant's row (a replica that took the batch over may plan it too)."""
        self._changed(
            "INSERT INTO batch_rows (batch_id, variant, row) VALUES (?, ?, ?) "
            "ON CONFLICT (batch_id, variant) DO NOTHING",
            batch_id, variant, self._json(row),
        )  # fmt: skip

    def replace_batch_rows(self, batch_id: str, rows: list[dict[str, Any]]) -> None:
        """Write a batch's finished table over its rows, in one transaction."""
        self._run_many(
            "INSERT INTO batch_rows (batch_id, variant, row) VALUES (?, ?, ?) "
            "ON CONFLICT (batch_id, variant) DO UPDATE SET row = excluded.row",
            [(batch_id, int(row["variant"]), self._json(row)) for row in rows],
        )

    def batch_rows(self, batch_id: str) -> list[dict[str, Any]]:
        """Return a batch's rows, by variant."""
        rows = self._query(
            "SELECT row FROM batch_rows WHERE batch_id = ? ORDER BY variant", batch_id
        )
        return [row["row"] for row in rows]

    # -- replicas --------------------------------------------------------------------------------
    def heartbeat(self) -> None:
        """Record that this replica is alive now (by the database's clock)."""
        self._changed(
            "INSERT INTO replicas (id, host, started_at, heartbeat_at) VALUES (?, ?, {now}, {now}) "
            "ON CONFLICT (id) DO UPDATE SET heartbeat_at = excluded.heartbeat_at",
            self.replica_id, socket.gethostname(),
        )  # fmt: skip

    def leave(self) -> None:
        """Forget this replica: what it left running is taken over at the next recovery."""
        self._changed("DELETE FROM replicas WHERE id = ?", self.replica_id)

    def recover(self, stale_after_s: float) -> Recovery:
        """Take over the jobs, uploads and batches of replicas gone or silent for ``stale_after_s``.

        A job they were running is queued again, or failed with a reason once it has been
        started :data:`MAX_ATTEMPTS` times. An upload they were sending is failed: whether the
        vehicle took the mission is unknown, and re-sending to a vehicle behind the operator's
        back is not this service's call. A batch they were running is queued again with the rows it
        has (it resumes where it stopped). Each step is one statement, so replicas recovering at
        once share the work and never both take one job.
        """
        failed = self._query(
            "UPDATE jobs SET status = 'failed', finished_at = ?, owner = NULL, error = "
            "'interrupted by a restart ' || attempts || ' times; not retried' "
            f"WHERE status = 'running' AND attempts >= ? AND {_dead_owner('jobs')} RETURNING id",
            time.time(), MAX_ATTEMPTS, self.replica_id, stale_after_s,
        )  # fmt: skip
        requeued = self._query(
            "UPDATE jobs SET status = 'queued', owner = NULL, progress = ? "
            f"WHERE status = 'running' AND {_dead_owner('jobs')} RETURNING id, created_at",
            self._json({}), self.replica_id, stale_after_s,
        )  # fmt: skip
        uploads = self._query(
            "UPDATE uploads SET status = 'failed', finished_at = ?, error = ? "
            f"WHERE status IN ('queued', 'running') AND {_dead_owner('uploads')} RETURNING id",
            time.time(), "interrupted by a service restart; the vehicle's mission is unknown: "
            "read it back before flying", self.replica_id, stale_after_s,
        )  # fmt: skip
        batches = self._query(
            "UPDATE batches SET status = 'queued', owner = NULL "
            f"WHERE status = 'running' AND {_dead_owner('batches')} RETURNING id",
            self.replica_id, stale_after_s,
        )  # fmt: skip
        return Recovery(
            [r["id"] for r in sorted(requeued, key=lambda r: float(r["created_at"]))],
            [r["id"] for r in failed],
            [r["id"] for r in uploads],
            [r["id"] for r in batches],
        )
