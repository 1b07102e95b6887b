"""The audit trail: who did what to which object, and when (append-only).

Repositories that change something a person is accountable for (an undone label, a
cancelled job, a user's role, token or access) write one event in the same transaction as
the change, so the change and its record commit together or not at all.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from mpctune.store.database import Database
from mpctune.store.models import AuditEvent
from mpctune.store.records import AuditRecord, JSONDict


def _record(row: AuditEvent) -> AuditRecord:
    return AuditRecord(
        id=row.id,
        at=row.at,
        actor_id=row.actor_id,
        action=row.action,
        object_kind=row.object_kind,
        object_id=row.object_id,
        detail=dict(row.detail),
    )


def add_event(
    s: Session,
    *,
    actor_id: int | None,
    action: str,
    object_kind: str,
    object_id: int,
    detail: JSONDict | None = None,
) -> None:
    """Add one event to the open transaction ``s`` (store-internal)."""
    s.add(
        AuditEvent(
            actor_id=actor_id,
            action=action,
            object_kind=object_kind,
            object_id=object_id,
            detail=dict(detail or {}),
        )
    )


class AuditRepository:
    """Reading the audit trail (events are written by the repositories that act)."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def list(
        self,
        *,
        object_kind: str | None = None,
        object_id: int | None = None,
        actor_id: int | None = None,
        limit: int = 500,
    ) -> list[AuditRecord]:
        """Events, newest first, optionally filtered."""
        query: Any = select(AuditEvent).order_by(AuditEvent.id.desc()).limit(limit)
        if object_kind is not None:
            query = query.where(AuditEvent.object_kind == object_kind)
        if object_id is not None:
            query = query.where(AuditEvent.object_id == object_id)
        if actor_id is not None:
            query = query.where(AuditEvent.actor_id == actor_id)
        with self._db.session(write=False) as s:
            return [_record(r) for r in s.scalars(query)]
