"""Batch studies: the batches and their tables' rows (lowobs schema 6).

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-20
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects.postgresql import DOUBLE_PRECISION, JSONB

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | None = None
depends_on: str | None = None


def upgrade() -> None:
    """Create the batches and their rows."""
    op.create_table(
        "batches",
        sa.Column("id", sa.Text, primary_key=True),
        sa.Column("status", sa.Text, nullable=False),
        sa.Column("request", JSONB, nullable=False),
        sa.Column("created_at", DOUBLE_PRECISION, nullable=False),
        sa.Column("started_at", DOUBLE_PRECISION),
        sa.Column("finished_at", DOUBLE_PRECISION),
        sa.Column("progress", JSONB, nullable=False, server_default=sa.text("'{}'::jsonb")),
        sa.Column("summary", JSONB),
        sa.Column("nominal_plan", JSONB),
        sa.Column("error", sa.Text),
        sa.Column("owner", sa.Text),
        sa.Column("cancel_requested", sa.Boolean, nullable=False, server_default=sa.false()),
    )
    op.create_index("batches_status", "batches", ["status", "created_at"])
    op.create_table(
        "batch_rows",
        sa.Column("batch_id", sa.Text, sa.ForeignKey("batches.id"), primary_key=True),
        sa.Column("variant", sa.Integer, primary_key=True),
        sa.Column("row", JSONB, nullable=False),
    )


def downgrade() -> None:
    """Drop the batches and their rows."""
    op.drop_table("batch_rows")
    op.drop_table("batches")
