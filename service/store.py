"""Persistence of planning jobs and uploads: an interface and its SQLite implementation.

Everything accepted is written before it is acknowledged, so a restart loses nothing: jobs that
were running when the process died are re-queued once (``attempts`` counts starts) and marked
failed with a reason after that.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled", "timed_out"]
UploadStatus = Literal["queued", "running", "succeeded", "failed"]
FINAL_JOB_STATUSES: frozenset[str] = frozenset({"succeeded", "failed", "cancelled", "timed_out"})
#: What a store raises when it cannot be read or written now (locked, full, I/O): retried by
#: the pool, 503 at the API, never the end of a thread.
STORE_ERRORS: tuple[type[Exception], ...] = (sqlite3.OperationalError, sqlite3.DatabaseError)
#: A job interrupted by a restart this many times is not tried again.
MAX_ATTEMPTS = 2


@dataclass
class JobRecord:
    """One planning job as stored."""

    id: str
    status: JobStatus
    scenario: dict[str, Any]
    created_at: float
    attempts: int = 0
    started_at: float | None = None
    finished_at: float | None = None
    progress: dict[str, Any] = field(default_factory=dict)
    result: dict[str, Any] | None = None
    error: str | None = None
    #: The solver's own output during the job (its last 64 KiB), never the service's log.
    solver_output: str | None = None


@dataclass
class UploadRecord:
    """One upload of a job's mission to a vehicle."""

    id: str
    job_id: str
    status: UploadStatus
    request: dict[str, Any]
    created_at: float
    finished_at: float | None = None
    outcome: dict[str, Any] | None = None
    error: str | None = None
    #: The transfer under way: {"stage", "done", "total"} ({} before the first item).
    progress: dict[str, Any] = field(default_factory=dict)


LiveStatus = Literal[
    "starting", "flying", "reconnecting", "complete", "stopped", "failed", "diverged"
]
#: A live mission in one of these states has a thread following its vehicle (or will, after a
#: restart); the others are over and keep only their record.
ACTIVE_LIVE_STATUSES: frozenset[str] = frozenset({"starting", "flying", "reconnecting"})


@dataclass
class LiveMissionRecord:
    """One live mission: a vehicle flying a plan, followed and re-planned by the service.

    ``plan`` is the plan in force, ``in_force`` the items and waypoints the vehicle holds for it
    (None until the first upload was verified), ``state`` the last telemetry summary.
    """

    id: str
    job_id: str
    status: LiveStatus
    request: dict[str, Any]
    created_at: float
    plan: dict[str, Any]
    in_force: dict[str, Any] | None = None
    state: dict[str, Any] = field(default_factory=dict)
    finished_at: float | None = None
    error: str | None = None


@dataclass
class LiveUpdateRecord:
    """One threat or route update of a live mission, and what its re-plan came to."""

    id: str
    mission_id: str
    status: str
    body: dict[str, Any]
    created_at: float
    record: dict[str, Any] | None = None


#: One flown position: (time.time(), plan time s, north km, east km, v north km/s, v east km/s,
#: current item, the vehicle's clock s or None).
FlownRow = tuple[float, float, float, float, float, float, int, float | None]


class Store(Protocol):
    """What the service needs from persistence."""

    def create_job(self, scenario: dict[str, Any]) -> JobRecord:
        """Persist a new queued job."""

    def get_job(self, job_id: str) -> JobRecord | None:
        """Return a job, or None."""

    def update_job(self, job_id: str, **fields: Any) -> None:
        """Change some fields of a job."""

    def jobs_with_status(self, *statuses: str) -> list[JobRecord]:
        """Return the jobs in these states, oldest first."""

    def create_upload(self, job_id: str, request: dict[str, Any]) -> UploadRecord:
        """Persist a new queued upload."""

    def get_upload(self, upload_id: str) -> UploadRecord | None:
        """Return an upload, or None."""

    def update_upload(self, upload_id: str, **fields: Any) -> None:
        """Change some fields of an upload."""

    def uploads_of(self, job_id: str) -> list[UploadRecord]:
        """Return a job's uploads, oldest first."""

    def create_live_mission(
        self, job_id: str, request: dict[str, Any], plan: dict[str, Any]
    ) -> LiveMissionRecord:
        """Persist a new live mission (status ``starting``)."""

    def get_live_mission(self, mission_id: str) -> LiveMissionRecord | None:
        """Return a live mission, or None."""

    def update_live_mission(self, mission_id: str, **fields: Any) -> None:
        """Change some fields of a live mission."""

    def live_missions_with_status(self, *statuses: str) -> list[LiveMissionRecord]:
        """Return the live missions in these states, oldest first."""

    def create_live_update(self, mission_id: str, body: dict[str, Any]) -> LiveUpdateRecord:
        """Persist a new update of a live mission (status ``queued``)."""

    def update_live_update(self, update_id: str, **fields: Any) -> None:
        """Change some fields of an update."""

    def live_updates_of(self, mission_id: str) -> list[LiveUpdateRecord]:
        """Return a live mission's updates, oldest first."""

    def append_flown(self, mission_id: str, rows: list[FlownRow]) -> None:
        """Append flown positions to a live mission's track."""

    def flown_of(self, mission_id: str) -> list[FlownRow]:
        """Return a live mission's flown positions, in the order heard."""

    def recover(self) -> tuple[list[str], list[str]]:
        """Handle what a dead process left running: return (re-queued, failed) job ids."""


_SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    scenario TEXT NOT NULL,
    created_at REAL NOT NULL,
    attempts INTEGER NOT NULL DEFAULT 0,
    started_at REAL,
    finished_at REAL,
    progress TEXT NOT NULL DEFAULT '{}',
    result TEXT,
    error TEXT,
    solver_output TEXT
);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs(status, created_at);
CREATE TABLE IF NOT EXISTS uploads (
    id TEXT PRIMARY KEY,
    job_id TEXT NOT NULL REFERENCES jobs(id),
    status TEXT NOT NULL,
    request TEXT NOT NULL,
    created_at REAL NOT NULL,
    finished_at REAL,
    outcome TEXT,
    error TEXT,
    progress TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX IF NOT EXISTS uploads_job ON uploads(job_id, created_at);
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS live_missions (
    id TEXT PRIMARY KEY,
    job_id TEXT NOT NULL REFERENCES jobs(id),
    status TEXT NOT NULL,
    request TEXT NOT NULL,
    created_at REAL NOT NULL,
    plan TEXT NOT NULL,
    in_force TEXT,
    state TEXT NOT NULL DEFAULT '{}',
    finished_at REAL,
    error TEXT
);
CREATE INDEX IF NOT EXISTS live_missions_status ON live_missions(status, created_at);
CREATE TABLE IF NOT EXISTS live_updates (
    id TEXT PRIMARY KEY,
    mission_id TEXT NOT NULL REFERENCES live_missions(id),
    status TEXT NOT NULL,
    body TEXT NOT NULL,
    created_at REAL NOT NULL,
    record TEXT
);
CREATE INDEX IF NOT EXISTS live_updates_mission ON live_updates(mission_id, created_at);
CREATE TABLE IF NOT EXISTS live_flown (
    mission_id TEXT NOT NULL REFERENCES live_missions(id),
    n INTEGER NOT NULL,
    time REAL NOT NULL,
    plan_time_s REAL NOT NULL,
    north_km REAL NOT NULL,
    east_km REAL NOT NULL,
    velocity_north_km_s REAL NOT NULL,
    velocity_east_km_s REAL NOT NULL,
    current_seq INTEGER NOT NULL,
    vehicle_time_s REAL,
    PRIMARY KEY (mission_id, n)
);
"""
#: PRAGMA user_version of the schema above. 1: before the version was kept (no meta table, no
#: solver_output); 2: before live missions (their tables are new, made by the schema itself);
#: 3: before an upload's progress was kept; each step of :data:`_MIGRATIONS` takes a store one
#: version up.
SCHEMA_VERSION = 4
_MIGRATIONS = {
    1: "ALTER TABLE jobs ADD COLUMN solver_output TEXT;"
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);",
    2: "",
    3: "ALTER TABLE uploads ADD COLUMN progress TEXT NOT NULL DEFAULT '{}';",
}
#: Beside the database: the id of the store this data directory holds. A marker without its
#: database (deleted, emptied) means the store was lost, not that this is a first start.
MARKER_NAME = "lowobs.store-id"


class StoreIntegrityError(RuntimeError):
    """The store on disk is missing, emptied, damaged, foreign or from a newer lowobs."""


_JSON_FIELDS = {
    "scenario", "progress", "result", "request", "outcome", "plan", "in_force", "state", "body",
    "record",
}  # fmt: skip
_COLUMNS = {
    "jobs": {"status", "scenario", "attempts", "started_at", "finished_at", "progress", "result",
             "error", "solver_output"},
    "uploads": {"status", "request", "finished_at", "outcome", "error", "progress"},
    "live_missions": {"status", "plan", "in_force", "state", "finished_at", "error"},
    "live_updates": {"status", "record"},
}  # fmt: skip


class SQLiteStore:
    """:class:`Store` on one SQLite file (WAL; one connection guarded by a lock)."""

    def __init__(self, path: Path, new_store: bool = False) -> None:
        """Open the store at ``path``, checked; create it on a data directory's first start.

        Parameters
        ----------
        new_store
            Start an empty store even though the data directory's marker says one was there
            (the operator's word that the old one is gone for good).

        Raises
        ------
        StoreIntegrityError
            A marker without its database (deleted or emptied: 108 jobs would silently be 404),
            a database failing ``PRAGMA integrity_check``, one whose id is not the marker's, or
            one from a newer schema.
        """
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        marker = path.with_name(MARKER_NAME)
        fresh = not path.exists() or path.stat().st_size == 0
        if fresh and marker.exists() and not new_store:
            raise StoreIntegrityError(
                f"store: {path} is {'missing' if not path.exists() else 'empty'} but {marker} "
                "says a store lived there: restore it from a backup, or start an empty one with "
                "LOWOBS_NEW_STORE=1"
            )
        self._lock = threading.Lock()
        self._db = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        try:
            self._open(fresh, marker)
        except BaseException:
            self._db.close()
            raise

    def _open(self, fresh: bool, marker: Path) -> None:
        db = self._db
        if not fresh:
            try:
                problems = [row[0] for row in db.execute("PRAGMA integrity_check").fetchall()]
            except sqlite3.DatabaseError as exc:
                problems = [str(exc)]
            if problems != ["ok"]:
                raise StoreIntegrityError(
                    f"store: {self.path} is damaged (integrity_check: {'; '.join(problems[:3])}): "
                    "restore it from a backup"
                )
        db.execute("PRAGMA journal_mode=WAL")
        db.execute("PRAGMA synchronous=FULL")  # acknowledged means on disk
        db.execute("PRAGMA foreign_keys=ON")
        version = int(db.execute("PRAGMA user_version").fetchone()[0])
        legacy = not fresh and version == 0  # a store from before the version was kept
        if version > SCHEMA_VERSION:
            raise StoreIntegrityError(
                f"store: {self.path} has schema version {version}, this lowobs knows up to "
                f"{SCHEMA_VERSION}: run the newer lowobs, or restore an older backup"
            )
        if legacy:
            version = 1
        while 0 < version < SCHEMA_VERSION:
            db.executescript(_MIGRATIONS[version])
            version += 1
        db.executescript(_SCHEMA)
        db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
        row = db.execute("SELECT value FROM meta WHERE key = 'store_id'").fetchone()
        store_id = row[0] if row else uuid.uuid4().hex
        if row is None:
            db.execute("INSERT INTO meta (key, value) VALUES ('store_id', ?)", (store_id,))
        recorded = marker.read_text(encoding="utf-8").strip() if marker.exists() else None
        if recorded is not None and recorded != store_id and not fresh:
            raise StoreIntegrityError(
                f"store: {self.path} is store {store_id}, but {marker} names {recorded}: another "
                "data directory's database was put here"
            )
        if recorded != store_id:
            marker.write_text(store_id + "\n", encoding="utf-8")
        self.store_id = store_id

    def close(self) -> None:
        """Close the database."""
        with self._lock:
            self._db.close()

    @staticmethod
    def _decode(row: sqlite3.Row | tuple[Any, ...], names: list[str]) -> dict[str, Any]:
        out = dict(zip(names, row, strict=True))
        for key in _JSON_FIELDS & out.keys():
            if out[key] is not None:
                out[key] = json.loads(out[key])
        return out

    def _query(self, sql: str, *args: Any) -> list[dict[str, Any]]:
        with self._lock:
            cursor = self._db.execute(sql, args)
            names = [d[0] for d in cursor.description]
            return [self._decode(row, names) for row in cursor.fetchall()]

    def _update(self, table: str, key: str, fields: dict[str, Any]) -> None:
        if not fields:
            return
        unknown = set(fields) - _COLUMNS[table]
        if unknown:  # column names go into the SQL text, so only known ones may
            raise ValueError(f"{table}: unknown field(s) {sorted(unknown)}")
        columns = ", ".join(f"{name} = ?" for name in fields)
        values = [json.dumps(v) if name in _JSON_FIELDS and v is not None else v
                  for name, v in fields.items()]  # fmt: skip
        with self._lock:
            self._db.execute(f"UPDATE {table} SET {columns} WHERE id = ?", [*values, key])

    def create_job(self, scenario: dict[str, Any]) -> JobRecord:
        """Persist a new queued job (on disk before this returns)."""
        job = JobRecord(uuid.uuid4().hex, "queued", scenario, time.time())
        with self._lock:
            self._db.execute(
                "INSERT INTO jobs (id, status, scenario, created_at) VALUES (?, ?, ?, ?)",
                (job.id, job.status, json.dumps(scenario), job.created_at),
            )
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
            f"SELECT * FROM jobs WHERE status IN ({marks}) ORDER BY created_at",
            *statuses,
        )
        return [JobRecord(**row) for row in rows]

    def create_upload(self, job_id: str, request: dict[str, Any]) -> UploadRecord:
        """Persist a new queued upload."""
        upload = UploadRecord(uuid.uuid4().hex, job_id, "queued", request, time.time())
        with self._lock:
            self._db.execute(
                "INSERT INTO uploads (id, job_id, status, request, created_at) "
                "VALUES (?, ?, ?, ?, ?)",
                (upload.id, job_id, upload.status, json.dumps(request), upload.created_at),
            )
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

    def create_live_mission(
        self, job_id: str, request: dict[str, Any], plan: dict[str, Any]
    ) -> LiveMissionRecord:
        """Persist a new live mission (status ``starting``; on disk before this returns)."""
        mission = LiveMissionRecord(
            uuid.uuid4().hex, job_id, "starting", request, time.time(), plan
        )
        with self._lock:
            self._db.execute(
                "INSERT INTO live_missions (id, job_id, status, request, created_at, plan) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (mission.id, job_id, mission.status, json.dumps(request), mission.created_at,
                 json.dumps(plan)),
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

    def create_live_update(self, mission_id: str, body: dict[str, Any]) -> LiveUpdateRecord:
        """Persist a new update (status ``queued``; on disk before this returns)."""
        update = LiveUpdateRecord(uuid.uuid4().hex, mission_id, "queued", body, time.time())
        with self._lock:
            self._db.execute(
                "INSERT INTO live_updates (id, mission_id, status, body, created_at) "
                "VALUES (?, ?, ?, ?, ?)",
                (update.id, mission_id, update.status, json.dumps(body), update.created_at),
            )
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
        """Append flown positions to a live mission's track (numbered after the last one)."""
        if not rows:
            return
        with self._lock:
            (last,) = self._db.execute(
                "SELECT COALESCE(MAX(n), -1) FROM live_flown WHERE mission_id = ?", (mission_id,)
            ).fetchone()
            self._db.execute("BEGIN")  # one transaction (one sync to disk) per batch
            try:
                self._db.executemany(
                    "INSERT INTO live_flown VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    [(mission_id, last + 1 + i, *row) for i, row in enumerate(rows)],
                )
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def flown_of(self, mission_id: str) -> list[FlownRow]:
        """Return a live mission's flown positions, in the order heard."""
        with self._lock:
            rows = self._db.execute(
                "SELECT time, plan_time_s, north_km, east_km, velocity_north_km_s, "
                "velocity_east_km_s, current_seq, vehicle_time_s FROM live_flown "
                "WHERE mission_id = ? ORDER BY n",
                (mission_id,),
            ).fetchall()
        return [tuple(row) for row in rows]

    def recover(self) -> tuple[list[str], list[str]]:
        """Re-queue jobs a dead process left running (once), fail them after that.

        Uploads that were in flight are marked failed: whether the vehicle took the mission is
        unknown, and re-sending to a vehicle behind the operator's back is not this service's call.
        """
        requeued, failed = [], []
        now = time.time()
        for job in self.jobs_with_status("running"):
            if job.attempts < MAX_ATTEMPTS:
                self.update_job(job.id, status="queued", progress={})
                requeued.append(job.id)
            else:
                self.update_job(
                    job.id, status="failed", finished_at=now,
                    error=f"interrupted by a restart {job.attempts} times; not retried",
                )  # fmt: skip
                failed.append(job.id)
        for row in self._query("SELECT id FROM uploads WHERE status IN ('queued', 'running')"):
            self.update_upload(
                row["id"], status="failed", finished_at=now,
                error="interrupted by a service restart; the vehicle's mission is unknown: "
                "read it back before flying",
            )  # fmt: skip
        return requeued, failed
