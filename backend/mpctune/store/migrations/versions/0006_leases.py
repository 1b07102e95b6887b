"""Leases and one grade per person and response (issue 14).

- ``leases``: a response handed to a calibrator by ``/labelling/next`` is kept from that
  calibrator's other sessions (tabs, devices) until it expires; a probe lease is what allows
  the calibrator's second grade of a response (the repeated probe);
- ``labels.probe``: the label is such a second grade;
- ``uq_labels_user_id_trajectory_id_first``: at most one live first grade per (person,
  response), so a second non-probe grade is refused by the schema even when two sessions
  race (the API answers 409).

Labels stored before this revision may hold several live grades of one response by one
person (two tabs were served the same response): every one after the first is marked a
probe, so the index can be built and no grade is lost.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-17 10:40:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

LIVE_FIRST = "deleted_at IS NULL AND NOT probe"


def upgrade() -> None:
    op.create_table(
        "leases",
        sa.Column("user_id", sa.Integer(), nullable=False),
        sa.Column("trajectory_id", sa.Integer(), nullable=False),
        sa.Column("probe", sa.Boolean(), nullable=False),
        sa.Column("expires_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["trajectory_id"],
            ["trajectories.id"],
            name=op.f("fk_leases_trajectory_id_trajectories"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["user_id"], ["users.id"], name=op.f("fk_leases_user_id_users"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("user_id", "trajectory_id", name=op.f("pk_leases")),
    )
    # Plain ADD COLUMN and CREATE INDEX (no table rebuild on SQLite; see 0004).
    op.add_column(
        "labels",
        sa.Column("probe", sa.Boolean(), server_default=sa.text("false"), nullable=False),
    )
    op.execute(
        "UPDATE labels SET probe = true "
        "WHERE deleted_at IS NULL AND user_id IS NOT NULL AND id > ("
        "  SELECT min(first.id) FROM labels AS first"
        "  WHERE first.user_id = labels.user_id"
        "  AND first.trajectory_id = labels.trajectory_id"
        "  AND first.deleted_at IS NULL)"
    )
    op.create_index(
        "uq_labels_user_id_trajectory_id_first",
        "labels",
        ["user_id", "trajectory_id"],
        unique=True,
        sqlite_where=sa.text(LIVE_FIRST),
        postgresql_where=sa.text(LIVE_FIRST),
    )


def downgrade() -> None:
    op.drop_index("uq_labels_user_id_trajectory_id_first", table_name="labels")
    op.drop_column("labels", "probe")
    op.drop_table("leases")
