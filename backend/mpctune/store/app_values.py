"""Named JSON values an admin edits at run time (e.g. the grading rubric), one row per key."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select

from mpctune.errors import InvalidInputError
from mpctune.store.database import Database
from mpctune.store.models import AppValue, utcnow
from mpctune.store.records import JSONDict

KEY_MAX = 64


@dataclass(frozen=True)
class AppValueRecord:
    """One stored value: its key, JSON object, and who saved it when."""

    key: str
    value: JSONDict
    updated_at: datetime
    updated_by: int | None


def _record(row: AppValue) -> AppValueRecord:
    return AppValueRecord(
        key=row.key, value=dict(row.value), updated_at=row.updated_at, updated_by=row.updated_by
    )


def _check_key(key: str) -> None:
    if not 1 <= len(key) <= KEY_MAX or not key.replace("_", "").replace(".", "").isalnum():
        raise InvalidInputError(f"key: 1 to {KEY_MAX} letters, digits, '_' or '.'")


class AppValueRepository:
    """Get and replace named values (last write wins; each write is one transaction)."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def get(self, key: str) -> AppValueRecord | None:
        """The value stored under ``key``, or ``None``."""
        _check_key(key)
        with self._db.session(write=False) as s:
            row = s.get(AppValue, key)
            return None if row is None else _record(row)

    def put(self, key: str, value: JSONDict, *, user_id: int | None) -> AppValueRecord:
        """Store ``value`` under ``key`` (replacing what was there)."""
        _check_key(key)
        if not isinstance(value, dict):
            raise InvalidInputError("value: must be a JSON object")
        with self._db.session() as s:
            row = s.scalar(select(AppValue).where(AppValue.key == key).with_for_update())
            if row is None:
                row = AppValue(key=key, value=value, updated_at=utcnow(), updated_by=user_id)
                s.add(row)
            else:
                row.value = value
                row.updated_at = utcnow()
                row.updated_by = user_id
            s.flush()
            return _record(row)
