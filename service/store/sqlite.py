"""The store on one SQLite file: the single-machine default.

One process owns the file (WAL, one connection guarded by a lock, ``synchronous=FULL`` so that
acknowledged means on disk). Its schema is versioned by ``PRAGMA user_version`` and migrated in
place at start-up; a marker file beside it tells a first start from a lost database.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

from service.store.records import StoreIntegrityError
from service.store.sql import SqlStore, new_replica_id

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
    solver_output TEXT,
    owner TEXT,
    cancel_requested INTEGER NOT NULL DEFAULT 0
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
    progress TEXT NOT NULL DEFAULT '{}',
    owner TEXT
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
    error TEXT,
    owner TEXT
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
CREATE TABLE IF NOT EXISTS replicas (
    id TEXT PRIMARY KEY,
    host TEXT NOT NULL,
    started_at REAL NOT NULL,
    heartbeat_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS batches (
    id TEXT PRIMARY KEY,
    status TEXT NOT NULL,
    request TEXT NOT NULL,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    progress TEXT NOT NULL DEFAULT '{}',
    summary TEXT,
    nominal_plan TEXT,
    error TEXT,
    owner TEXT,
    cancel_requested INTEGER NOT NULL DEFAULT 0
);
CREATE INDEX IF NOT EXISTS batches_status ON batches(status, created_at);
CREATE TABLE IF NOT EXISTS batch_rows (
    batch_id TEXT NOT NULL REFERENCES batches(id),
    variant INTEGER NOT NULL,
    row TEXT NOT NULL,
    PRIMARY KEY (batch_id, variant)
);
"""

#: PRAGMA user_version of the schema above. 1: before the version was kept (no meta table, no
#: solver_output); 2: before live missions;
#: 3: before an upload's progress was kept; 4: before replicas owned their work (owner,
#: cancel_requested; the replicas table is new); 5: before batch studies (their tables are new,
#: made by the schema itself); each step of :data:`_MIGRATIONS` takes a store one version up.
SCHEMA_VERSION = 6
_MIGRATIONS = {
    1: "ALTER TABLE jobs ADD COLUMN solver_output TEXT;"
    "CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);",
    # Version 3's live-mission table, as it was (4 -> 5 gives it its owner; its updates and
    # flown tables are unchanged since, and made by the schema itself).
    2: """CREATE TABLE IF NOT EXISTS live_missions (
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
);""",
    3: "ALTER TABLE uploads ADD COLUMN progress TEXT NOT NULL DEFAULT '{}';",
    4: "ALTER TABLE jobs ADD COLUMN owner TEXT;"
    "ALTER TABLE jobs ADD COLUMN cancel_requested INTEGER NOT NULL DEFAULT 0;"
    "ALTER TABLE uploads ADD COLUMN owner TEXT;"
    "ALTER TABLE live_missions ADD COLUMN owner TEXT;",
    5: "",
}
#: Beside the database: the id of the store this data directory holds. A marker without its
#: database (deleted, emptied) means the store was lost, not that this is a first start.
MARKER_NAME = "lowobs.store-id"


class SQLiteStore(SqlStore):
    """:class:`~service.store.records.Store` on one SQLite file, for one process."""

    NOW_SQL: ClassVar[str] = "((julianday('now') - 2440587.5) * 86400.0)"
    #: One process per file: at its start, whatever another process left running is its own.
    shared = False

    def __init__(self, path: Path, new_store: bool = False, replica_id: str | None = None) -> None:
        """Open the store at ``path``, checked; create it on a data directory's first start.

        Parameters
        ----------
        new_store
            Start an empty store even though the data directory's marker says one was there
            (the operator's word that the old one is gone for good).
        replica_id
            This process's id as owner of what it runs (a new one by default).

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
        self.replica_id = replica_id or new_replica_id()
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

    def describe(self) -> str:
        """Return the file and its schema version."""
        return f"SQLite {self.path} at schema version {SCHEMA_VERSION}"

    def _run(self, sql: str, args: Sequence[Any] = ()) -> tuple[list[dict[str, Any]], int]:
        with self._lock:
            cursor = self._db.execute(sql, tuple(args))
            if cursor.description is None:
                return [], cursor.rowcount
            names = [d[0] for d in cursor.description]
            rows = [dict(zip(names, row, strict=True)) for row in cursor.fetchall()]
            return rows, len(rows)

    def _run_many(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        with self._lock:
            self._db.execute("BEGIN")  # one transaction (one sync to disk) per batch
            try:
                self._db.executemany(sql, rows)
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _json(self, value: Any) -> Any:
        return json.dumps(value)
