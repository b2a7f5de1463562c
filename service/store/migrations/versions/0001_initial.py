"""The store as of lowobs schema 5, with the replicas sharing it.

Revision ID: 0001
Revises:
Create Date: 2026-12-20
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects.postgresql import DOUBLE_PRECISION, JSONB

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | None = None
depends_on: str | None = None

_EMPTY = sa.text("'{}'::jsonb")


def upgrade() -> None:
    """Create every table of the store."""
    op.create_table(
        "jobs",
        sa.Column("id", sa.Text, primary_key=True),
        sa.Column("status", sa.Text, nullable=False),
        sa.Column("scenario", JSONB, nullable=False),
        sa.Column("created_at", DOUBLE_PRECISION, nullable=False),
        sa.Column("attempts", sa.Integer, nullable=False, server_default="0"),
        sa.Column("started_at", DOUBLE_PRECISION),
        sa.Column("finished_at", DOUBLE_PRECISION),
        sa.Column("progress", JSONB, nullable=False, server_default=_EMPTY),
        sa.Column("result", JSONB),
        sa.Column("error", sa.Text),
        sa.Column("solver_output", sa.Text),
        sa.Column("owner", sa.Text),
        sa.Column("cancel_requested", sa.Boolean, nullable=False, server_default=sa.false()),
    )
    op.create_index("jobs_status", "jobs", ["status", "created_at"])
    op.create_table(
        "uploads",
        sa.Column("id", sa.Text, primary_key=True),
        sa.Column("job_id", sa.Text, sa.ForeignKey("jobs.id"), nullable=False),
        sa.Column("status", sa.Text, nullable=False),
        sa.Column("request", JSONB, nullable=False),
        sa.Column("created_at", DOUBLE_PRECISION, nullable=False),
        sa.Column("finished_at", DOUBLE_PRECISION),
        sa.Column("outcome", JSONB),
        sa.Column("error", sa.Text),
        sa.Column("progress", JSONB, nullable=False, server_default=_EMPTY),
        sa.Column("owner", sa.Text),
    )
    op.create_index("uploads_job", "uploads", ["job_id", "created_at"])
    op.create_table(
        "meta",
        sa.Column("key", sa.Text, primary_key=True),
        sa.Column("value", sa.Text, nullable=False),
    )
    op.create_table(
        "live_missions",
        sa.Column("id", sa.Text, primary_key=True),
        sa.Column("job_id", sa.Text, sa.ForeignKey("jobs.id"), nullable=False),
        sa.Column("status", sa.Text, nullable=False),
        sa.Column("request", JSONB, nullable=False),
        sa.Column("created_at", DOUBLE_PRECISION, nullable=False),
        sa.Column("plan", JSONB, nullable=False),
        sa.Column("in_force", JSONB),
        sa.Column("state", JSONB, nullable=False, server_default=_EMPTY),
        sa.Column("finished_at", DOUBLE_PRECISION),
        sa.Column("error", sa.Text),
        sa.Column("owner", sa.Text),
    )
    op.create_index("live_missions_status", "live_missions", ["status", "created_at"])
    op.create_table(
        "live_updates",
        sa.Column("id", sa.Text, primary_key=True),
        sa.Column("mission_id", sa.Text, sa.ForeignKey("live_missions.id"), nullable=False),
        sa.Column("status", sa.Text, nullable=False),
        sa.Column("body", JSONB, nullable=False),
        sa.Column("created_at", DOUBLE_PRECISION, nullable=False),
        sa.Column("record", JSONB),
    )
    op.create_index("live_updates_mission", "live_updates", ["mission_id", "created_at"])
    op.create_table(
        "live_flown",
        sa.Column("mission_id", sa.Text, sa.ForeignKey("live_missions.id"), primary_key=True),
        sa.Column("n", sa.Integer, primary_key=True),
        sa.Column("time", DOUBLE_PRECISION, nullable=False),
        sa.Column("plan_time_s", DOUBLE_PRECISION, nullable=False),
        sa.Column("north_km", DOUBLE_PRECISION, nullable=False),
        sa.Column("east_km", DOUBLE_PRECISION, nullable=False),
        sa.Column("velocity_north_km_s", DOUBLE_PRECISION, nullable=False),
        sa.Column("velocity_east_km_s", DOUBLE_PRECISION, nullable=False),
        sa.Column("current_seq", sa.Integer, nullable=False),
        sa.Column("vehicle_time_s", DOUBLE_PRECISION),
    )
    op.create_table(
        "replicas",
        sa.Column("id", sa.Text, primary_key=True),
        sa.Column("host", sa.Text, nullable=False),
        sa.Column("started_at", DOUBLE_PRECISION, nullable=False),
        sa.Column("heartbeat_at", DOUBLE_PRECISION, nullable=False),
    )


def downgrade() -> None:
    """Drop every table of the store (its data with it)."""
    for table in ("replicas", "live_flown", "live_updates", "live_missions", "meta", "uploads"):
        op.drop_table(table)
    op.drop_table("jobs")
