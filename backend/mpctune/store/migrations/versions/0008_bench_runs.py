"""Bench runs: a test bench's uploaded result of a refinement session's run request.

- ``bench_runs``: one row per (session, run) with the trajectory (source ``bench``) the
  upload became, the digest of what was uploaded (a retry of the same upload finds the row,
  a different one is refused), the bench's name, who uploaded it and the upload's metadata.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-17 17:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0008"
down_revision = "0007"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "bench_runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("session_id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("trajectory_id", sa.Integer(), nullable=False),
        sa.Column("sha256", sa.String(length=64), nullable=False),
        sa.Column("bench", sa.String(length=64), nullable=True),
        sa.Column("uploaded_by", sa.Integer(), nullable=True),
        sa.Column("meta", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["session_id"],
            ["jobs.id"],
            name=op.f("fk_bench_runs_session_id_jobs"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["trajectory_id"],
            ["trajectories.id"],
            name=op.f("fk_bench_runs_trajectory_id_trajectories"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_bench_runs")),
        sa.UniqueConstraint("session_id", "run_id", name=op.f("uq_bench_runs_session_id_run_id")),
        sa.UniqueConstraint("trajectory_id", name=op.f("uq_bench_runs_trajectory_id")),
    )


def downgrade() -> None:
    op.drop_table("bench_runs")
