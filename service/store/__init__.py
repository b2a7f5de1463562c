"""Persistence of jobs, uploads, live missions and batch studies: an interface, two databases.

Everything accepted is written before it is acknowledged, so a restart loses nothing: jobs that
were running when their process died are re-queued once (``attempts`` counts starts) and marked
failed with a reason after that. One machine keeps its store in a SQLite file (the default);
several replicas share one PostgreSQL database (``LOWOBS_DATABASE_URL``).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import psycopg

from service.store.postgres import PostgresStore, upgrade_schema
from service.store.records import (
    ACTIVE_LIVE_STATUSES,
    FINAL_BATCH_STATUSES,
    FINAL_JOB_STATUSES,
    MAX_ATTEMPTS,
    BatchRecord,
    BatchStatus,
    FlownRow,
    JobRecord,
    JobStatus,
    LiveMissionRecord,
    LiveStatus,
    LiveUpdateRecord,
    Recovery,
    Store,
    StoreIntegrityError,
    UploadRecord,
    UploadStatus,
)
from service.store.sqlite import MARKER_NAME, SCHEMA_VERSION, SQLiteStore

__all__ = [
    "ACTIVE_LIVE_STATUSES", "FINAL_BATCH_STATUSES", "FINAL_JOB_STATUSES", "MARKER_NAME",
    "MAX_ATTEMPTS", "SCHEMA_VERSION", "STORE_ERRORS", "BatchRecord", "BatchStatus", "FlownRow",
    "JobRecord", "JobStatus", "LiveMissionRecord", "LiveStatus", "LiveUpdateRecord",
    "PostgresStore", "Recovery", "SQLiteStore", "Store", "StoreIntegrityError", "UploadRecord",
    "UploadStatus", "open_store", "upgrade_schema",
]  # fmt: skip

#: What a store raises when it cannot be read or written now (locked, full, I/O, a lost
#: connection, an exhausted pool): retried by the pool, 503 at the API, never the end of a thread.
STORE_ERRORS: tuple[type[Exception], ...] = (
    sqlite3.OperationalError, sqlite3.DatabaseError, psycopg.OperationalError,
)  # fmt: skip


def open_store(database_url: str | None, sqlite_path: Path, new_store: bool = False) -> Store:
    """Open the store ``database_url`` names, or the SQLite file ``sqlite_path`` without one.

    Parameters
    ----------
    database_url
        ``postgresql://...`` (or ``postgres://...``) for a shared PostgreSQL store,
        ``sqlite:///path/to/file`` for a SQLite file elsewhere; None: ``sqlite_path``.
    new_store
        SQLite only: start empty although the marker says a store lived there.

    Raises
    ------
    ValueError
        A URL of another kind, named with what is taken.
    """
    if database_url is None:
        return SQLiteStore(sqlite_path, new_store=new_store)
    scheme = database_url.split(":", 1)[0].lower()
    if scheme in ("postgresql", "postgres"):
        return PostgresStore(database_url)
    if scheme == "sqlite" and database_url.startswith("sqlite:///"):
        return SQLiteStore(Path(database_url.removeprefix("sqlite:///")), new_store=new_store)
    raise ValueError(
        f"database_url: got a {scheme!r} URL; expected postgresql://user@host:port/db or "
        "sqlite:///path/to/file"
    )
