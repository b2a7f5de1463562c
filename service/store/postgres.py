"""The store on PostgreSQL, shared by any number of service replicas.

Connections come from a psycopg 3 pool; every statement runs in its own transaction. The
schema is Alembic's (:mod:`service.store.migrations`), brought to its head at start-up under an
advisory lock, so replicas starting together migrate once; ``lowobs db upgrade`` does the same
ahead of a deployment.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar

import psycopg
import sqlalchemy
from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util import CommandError
from psycopg.rows import dict_row
from psycopg.types.json import Jsonb
from psycopg_pool import ConnectionPool

from service.store.records import StoreIntegrityError
from service.store.sql import SqlStore, new_replica_id

MIGRATIONS_DIR = Path(__file__).with_name("migrations")
#: pg_advisory_xact_lock key held while the schema is migrated ("lowobs" in ASCII).
_SCHEMA_LOCK = 0x6C6F776F6273


def alembic_config() -> Config:
    """Alembic's configuration for the store's migrations (no ``alembic.ini`` needed)."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    return config


def schema_engine(url: str) -> sqlalchemy.Engine:
    """Return a SQLAlchemy engine on ``url`` for Alembic alone, connecting through psycopg 3.

    The URL is libpq's (``postgresql://...`` or ``key=value``), handed to psycopg as it is, so
    what works for the store works here.
    """
    return sqlalchemy.create_engine(
        "postgresql+psycopg://",
        creator=lambda: psycopg.connect(url),
        poolclass=sqlalchemy.NullPool,
    )


def upgrade_schema(url: str) -> str:
    """Bring the database at ``url`` to the newest schema; return its revision.

    Raises
    ------
    StoreIntegrityError
        The database holds a revision this lowobs does not know (a newer lowobs migrated it).
    """
    config = alembic_config()
    head = ScriptDirectory.from_config(config).get_current_head()
    with schema_engine(url).begin() as connection:
        connection.execute(sqlalchemy.text("SELECT pg_advisory_xact_lock(:key)"),
                           {"key": _SCHEMA_LOCK})  # fmt: skip
        current = MigrationContext.configure(connection).get_current_revision()
        config.attributes["connection"] = connection
        try:
            command.upgrade(config, "head")
        except CommandError as exc:
            raise StoreIntegrityError(
                f"store: the database has schema revision {current!r}, this lowobs knows up "
                f"to {head!r}: run the newer lowobs, or restore an older backup ({exc})"
            ) from exc
    assert head is not None
    return head


class PostgresStore(SqlStore):
    """:class:`~service.store.records.Store` on PostgreSQL (``LOWOBS_DATABASE_URL``).

    Parameters
    ----------
    url
        libpq connection string or URL, e.g. ``postgresql://lowobs@db:5432/lowobs``.
    replica_id
        This process's id as owner of what it runs (a new one by default).
    pool_size
        Most connections held (the pool, the upload and live threads and the API's share them).
    """

    NOW_SQL: ClassVar[str] = "(extract(epoch FROM clock_timestamp())::double precision)"
    shared = True

    def __init__(self, url: str, replica_id: str | None = None, pool_size: int = 10) -> None:
        self.replica_id = replica_id or new_replica_id()
        self._url = url
        self.revision = upgrade_schema(url)
        self._pool = ConnectionPool(
            url, min_size=1, max_size=pool_size, kwargs={"row_factory": dict_row},
            open=True, name=f"lowobs-{self.replica_id}",
        )  # fmt: skip
        try:
            self._pool.wait(timeout=30.0)
            rows, _ = self._run(
                "INSERT INTO meta (key, value) VALUES ('store_id', %s) ON CONFLICT (key) "
                "DO UPDATE SET value = meta.value RETURNING value",
                (uuid.uuid4().hex,),
            )
        except BaseException:
            self._pool.close()
            raise
        self.store_id = str(rows[0]["value"])

    def close(self) -> None:
        """Close the pool's connections."""
        self._pool.close()

    def describe(self) -> str:
        """Return the server and database, and the schema's revision."""
        info = psycopg.conninfo.conninfo_to_dict(self._url)
        host, port = info.get("host", "localhost"), info.get("port", 5432)
        where = f"{host}:{port}/{info.get('dbname', '')}"
        return f"PostgreSQL {where} at revision {self.revision}"

    def _run(self, sql: str, args: Sequence[Any] = ()) -> tuple[list[dict[str, Any]], int]:
        with self._pool.connection() as connection:  # commits as the block ends
            cursor = connection.execute(sql.replace("?", "%s"), tuple(args))
            rows: list[dict[str, Any]] = []
            if cursor.description is not None:
                rows = cursor.fetchall()  # type: ignore[assignment]  # dict_row, set at connect
            return rows, cursor.rowcount

    def _run_many(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        with self._pool.connection() as connection, connection.cursor() as cursor:
            cursor.executemany(sql.replace("?", "%s"), rows)

    def _json(self, value: Any) -> Any:
        return Jsonb(value)
