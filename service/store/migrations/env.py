"""Alembic's entry point for the Postgres store's schema (``lowobs db upgrade`` runs it).

lowobs passes its own connection (already holding the schema's advisory lock, in one
transaction); ``alembic -x url=postgresql://...`` from a shell gets one made from the URL.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection

from service.store.postgres import schema_engine


def _migrate(connection: Connection) -> None:
    context.configure(connection=connection, target_metadata=None, transactional_ddl=True)
    with context.begin_transaction():
        context.run_migrations()


connection = context.config.attributes.get("connection")
if connection is not None:
    _migrate(connection)
else:
    url = context.get_x_argument(as_dictionary=True).get("url")
    if not url:
        raise SystemExit("alembic: give the database as -x url=postgresql://...")
    with schema_engine(url).begin() as made:
        _migrate(made)
