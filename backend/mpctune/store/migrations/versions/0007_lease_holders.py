"""Lease holders: which session of a calibrator holds a lease.

- ``leases.holder``: the client session (one browser tab) a response was handed to; that
  session may be handed it again (after a reload, or when it dropped its queue), the same
  calibrator's other sessions may not. ``''`` for a client that names no session (it is
  never handed a response it holds a lease on).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17 11:20:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column(
        "leases",
        sa.Column("holder", sa.String(length=64), server_default=sa.text("''"), nullable=False),
    )


def downgrade() -> None:
    op.drop_column("leases", "holder")
