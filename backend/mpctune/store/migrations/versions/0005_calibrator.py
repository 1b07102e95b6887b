"""Calibrator side: per-output comparison verdicts and a small key-value table (the rubric).

- ``comparisons.verdicts``: ``{"boost": "a"|"b"|"tie", "egr": ...}`` beside the overall
  ``outcome`` (NULL for comparisons stored before, or without per-output verdicts);
- ``app_values``: named JSON values edited by admins (the grading rubric under ``rubric``);
- ``workers.ready_at``: when a worker finished warming up (NULL while it compiles kernels),
  so the Jobs page can say "warming up" instead of counting it as ready.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-17 07:20:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "app_values",
        sa.Column("key", sa.String(length=64), nullable=False),
        sa.Column("value", sa.JSON(), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_by", sa.Integer(), nullable=True),
        sa.PrimaryKeyConstraint("key", name=op.f("pk_app_values")),
    )
    # Plain ADD COLUMN (no table rebuild on SQLite).
    op.add_column("comparisons", sa.Column("verdicts", sa.JSON(), nullable=True))
    op.add_column("workers", sa.Column("ready_at", sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    op.drop_column("workers", "ready_at")
    op.drop_column("comparisons", "verdicts")
    op.drop_table("app_values")
