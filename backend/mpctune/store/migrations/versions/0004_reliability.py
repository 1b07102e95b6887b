"""Reliability and accountability: job client keys and cancel authors, soft-deleted labels,
disabled users, and an audit trail.

- ``jobs.client_key`` (unique per submitter): ``POST /jobs`` retried with the same key
  returns the job it queued the first time instead of queueing a second one;
- ``jobs.cancelled_by``: who cancelled the job;
- ``labels.deleted_at`` / ``labels.deleted_by``: an undo keeps the row (a model trained on
  the label still names an existing label), and every read but provenance ignores it;
- ``users.disabled``: a disabled user's token is refused;
- ``audit_events``: who did what to which object, when (label deleted, job cancelled,
  user's role changed, token rotated or revoked, user disabled).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17 07:05:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None


# Plain ADD COLUMN and CREATE INDEX only: on SQLite a constraint change rebuilds the table,
# and dropping the old ``jobs`` or ``labels`` table would cascade into the rows that point
# at them. So the two author columns carry no foreign key (users are disabled, never
# deleted), and the client-key uniqueness is a unique index.


def upgrade() -> None:
    op.create_table(
        "audit_events",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("actor_id", sa.Integer(), nullable=True),
        sa.Column("action", sa.String(length=32), nullable=False),
        sa.Column("object_kind", sa.String(length=32), nullable=False),
        sa.Column("object_id", sa.Integer(), nullable=False),
        sa.Column("detail", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_audit_events")),
    )
    op.create_index("ix_audit_events_object", "audit_events", ["object_kind", "object_id"])
    op.add_column("jobs", sa.Column("client_key", sa.String(length=64), nullable=True))
    op.add_column("jobs", sa.Column("cancelled_by", sa.Integer(), nullable=True))
    op.create_index(
        "uq_jobs_submitted_by_client_key", "jobs", ["submitted_by", "client_key"], unique=True
    )
    op.add_column("labels", sa.Column("deleted_at", sa.DateTime(timezone=True), nullable=True))
    op.add_column("labels", sa.Column("deleted_by", sa.Integer(), nullable=True))
    op.add_column(
        "users",
        sa.Column("disabled", sa.Boolean(), server_default=sa.text("false"), nullable=False),
    )


def downgrade() -> None:
    # DROP COLUMN in place (SQLite >= 3.35 and PostgreSQL), no table rebuild.
    op.drop_column("users", "disabled")
    op.drop_column("labels", "deleted_by")
    op.drop_column("labels", "deleted_at")
    op.drop_index("uq_jobs_submitted_by_client_key", table_name="jobs")
    op.drop_column("jobs", "cancelled_by")
    op.drop_column("jobs", "client_key")
    op.drop_index("ix_audit_events_object", table_name="audit_events")
    op.drop_table("audit_events")
