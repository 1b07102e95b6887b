"""Validations: every validation of a controller set is kept (was one overwritten slot).

The old ``controller_sets.validation`` slot stays (read by nothing new, written by nothing
new); each non-empty slot is copied into ``validations`` as a legacy row (one plant, no
baseline, no verdict), so a set's history starts with what was there.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-17 07:00:00
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def _legacy_summary(validation: dict[str, Any]) -> dict[str, Any]:
    """The summary of an old single-slot validation: its one plant's tuned tracking."""
    plant = str(validation.get("plant", "airpath4"))
    return {
        "legacy": True,
        "plants": [plant],
        "verdict": None,
        "per_plant": {plant: {"eudc": {"tuned": validation.get("tracking"), "default": None}}},
    }


def _copy_legacy_slots() -> None:
    conn = op.get_bind()
    sets = sa.table(
        "controller_sets",
        sa.column("id", sa.Integer()),
        sa.column("validation", sa.JSON()),
    )
    validations = sa.table(
        "validations",
        sa.column("controller_set_id", sa.Integer()),
        sa.column("job_id", sa.Integer()),
        sa.column("created_at", sa.DateTime(timezone=True)),
        sa.column("plants", sa.JSON()),
        sa.column("summary", sa.JSON()),
        sa.column("series", sa.JSON()),
    )
    rows = conn.execute(sa.select(sets.c.id, sets.c.validation)).all()
    now = datetime.now(UTC)
    for set_id, validation in rows:
        if not isinstance(validation, dict) or not validation:
            continue
        summary = _legacy_summary(validation)
        job_id = validation.get("job_id")
        # The job may be gone (job rows can be deleted); the FK would refuse a dangling id.
        if job_id is not None:
            found = conn.execute(sa.text("SELECT 1 FROM jobs WHERE id = :i"), {"i": job_id})
            job_id = job_id if found.first() is not None else None
        conn.execute(
            validations.insert().values(
                controller_set_id=set_id,
                job_id=job_id,
                created_at=now,
                plants=summary["plants"],
                summary=summary,
                series={"legacy_cycle": validation},
            )
        )


def upgrade() -> None:
    op.create_table(
        "validations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("controller_set_id", sa.Integer(), nullable=False),
        sa.Column("job_id", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("plants", sa.JSON(), nullable=False),
        sa.Column("summary", sa.JSON(), nullable=False),
        sa.Column("series", sa.JSON(), nullable=True),
        sa.ForeignKeyConstraint(
            ["controller_set_id"],
            ["controller_sets.id"],
            name=op.f("fk_validations_controller_set_id_controller_sets"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["job_id"],
            ["jobs.id"],
            name=op.f("fk_validations_job_id_jobs"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_validations")),
        sa.UniqueConstraint("job_id", name=op.f("uq_validations_job_id")),
    )
    with op.batch_alter_table("validations", schema=None) as batch_op:
        batch_op.create_index(
            "ix_validations_controller_set_id", ["controller_set_id", "id"], unique=False
        )
    _copy_legacy_slots()


def downgrade() -> None:
    with op.batch_alter_table("validations", schema=None) as batch_op:
        batch_op.drop_index("ix_validations_controller_set_id")
    op.drop_table("validations")
