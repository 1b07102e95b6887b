"""Validations of controller sets: every one kept, listed newest first."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import defer

from mpctune.errors import InvalidInputError, NotFoundError
from mpctune.store.database import Database, insert_once
from mpctune.store.models import ControllerSet, Validation
from mpctune.store.records import JSONDict, ValidationRecord


def _record(row: Validation, *, with_series: bool = True) -> ValidationRecord:
    return ValidationRecord(
        id=row.id,
        controller_set_id=row.controller_set_id,
        job_id=row.job_id,
        created_at=row.created_at,
        plants=[str(p) for p in row.plants],
        summary=dict(row.summary),
        series=(dict(row.series) if row.series is not None else None) if with_series else None,
    )


class ValidationRepository:
    """Validations of controller sets (format in :class:`~mpctune.store.ValidationRecord`).

    Rules: a validation belongs to one controller set (deleted with it); at most one per
    job, so a job task re-run after a crash finds its row instead of adding a second.
    """

    def __init__(self, db: Database) -> None:
        self._db = db

    def add(
        self,
        controller_set_id: int,
        *,
        plants: Sequence[str],
        summary: JSONDict,
        series: JSONDict | None = None,
        job_id: int | None = None,
    ) -> ValidationRecord:
        """Store a validation; for a ``job_id`` that has one already, return that one.

        Raises
        ------
        NotFoundError
            No controller set ``controller_set_id``.
        InvalidInputError
            ``plants`` empty.
        """
        names = [str(p) for p in plants]
        if not names:
            raise InvalidInputError("plants: a validation needs at least one plant")
        with self._db.session() as s:
            if s.get(ControllerSet, controller_set_id) is None:
                raise NotFoundError(f"controller set {controller_set_id} not found")

            def find() -> Validation | None:
                if job_id is None:
                    return None
                return s.scalar(select(Validation).where(Validation.job_id == job_id))

            def make() -> Validation:
                return Validation(
                    controller_set_id=controller_set_id,
                    job_id=job_id,
                    plants=names,
                    summary=dict(summary),
                    series=None if series is None else dict(series),
                )

            row, _ = insert_once(s, find, make)
            s.flush()
            return _record(row)

    def get(self, validation_id: int, *, controller_set_id: int | None = None) -> ValidationRecord:
        """One validation (of ``controller_set_id`` if given); NotFoundError otherwise."""
        with self._db.session(write=False) as s:
            row = s.get(Validation, validation_id)
            if row is None or (
                controller_set_id is not None and row.controller_set_id != controller_set_id
            ):
                owner = "" if controller_set_id is None else f" of set {controller_set_id}"
                raise NotFoundError(f"validation {validation_id}{owner} not found")
            return _record(row)

    def list(self, controller_set_id: int, *, with_series: bool = False) -> list[ValidationRecord]:
        """A set's validations, newest first (``series`` None unless ``with_series``)."""
        query = (
            select(Validation)
            .where(Validation.controller_set_id == controller_set_id)
            .order_by(Validation.id.desc())
        )
        if not with_series:
            query = query.options(defer(Validation.series))  # plots' arrays: megabytes
        with self._db.session(write=False) as s:
            return [_record(r, with_series=with_series) for r in s.scalars(query)]

    def latest(self, controller_set_id: int) -> ValidationRecord | None:
        """The newest validation of a set (with series), or None."""
        query = (
            select(Validation)
            .where(Validation.controller_set_id == controller_set_id)
            .order_by(Validation.id.desc())
            .limit(1)
        )
        with self._db.session(write=False) as s:
            row = s.scalar(query)
            return None if row is None else _record(row)

    def latest_per_set(self) -> dict[int, ValidationRecord]:
        """``{controller set id: its newest validation}`` (series left out), in one query."""
        newest = (
            select(func.max(Validation.id)).group_by(Validation.controller_set_id).scalar_subquery()
        )
        query = (
            select(Validation).where(Validation.id.in_(newest)).options(defer(Validation.series))
        )
        with self._db.session(write=False) as s:
            return {r.controller_set_id: _record(r, with_series=False) for r in s.scalars(query)}
