"""Grades, skips and pairwise comparisons, idempotent by (user, client key)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import cache
from typing import Any

import numpy as np
from sqlalchemy import bindparam, delete, func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from mpctune.conventions import GRADE_MAX, GRADE_MIN
from mpctune.errors import ConflictError, InvalidInputError, NotFoundError, PermissionDeniedError
from mpctune.store import arrays
from mpctune.store.audit import add_event
from mpctune.store.database import Database, insert_ignoring_conflicts, insert_once
from mpctune.store.models import Comparison, Label, Lease, Skip, Trajectory, utcnow
from mpctune.store.records import (
    ComparisonRecord,
    LabelKind,
    LabelRecord,
    Outcome,
    TrainingSet,
)

CLIENT_KEY_MAX = 64


def label_record(row: Label) -> LabelRecord:
    """The frozen record of an ORM row (store-internal)."""
    return LabelRecord(
        id=row.id,
        trajectory_id=row.trajectory_id,
        user_id=row.user_id,
        grade=row.grade,
        kind=LabelKind(row.kind),
        client_key=row.client_key,
        time_taken_ms=row.time_taken_ms,
        created_at=row.created_at,
        deleted_at=row.deleted_at,
        deleted_by=row.deleted_by,
    )


def _comparison_record(row: Comparison) -> ComparisonRecord:
    return ComparisonRecord(
        id=row.id,
        a_id=row.a_id,
        b_id=row.b_id,
        user_id=row.user_id,
        outcome=Outcome(row.outcome),
        client_key=row.client_key,
        created_at=row.created_at,
        verdicts=None if row.verdicts is None else dict(row.verdicts),
    )


#: Outputs a comparison can give a verdict on, beside the overall outcome.
VERDICT_OUTPUTS = ("boost", "egr")


def _check_verdicts(verdicts: Mapping[str, str] | None) -> dict[str, str] | None:
    if verdicts is None:
        return None
    unknown = sorted(set(verdicts) - set(VERDICT_OUTPUTS))
    if unknown or not verdicts:
        raise InvalidInputError(f"verdicts: keys must be among {', '.join(VERDICT_OUTPUTS)}")
    try:
        return {k: Outcome(v).value for k, v in verdicts.items()}
    except ValueError:
        raise InvalidInputError("verdicts: each must be a, b or tie") from None


def _check_key(client_key: str) -> None:
    if not 1 <= len(client_key) <= CLIENT_KEY_MAX:
        raise InvalidInputError(f"client_key: must be 1 to {CLIENT_KEY_MAX} characters")


def _check_trajectory(s: Session, trajectory_id: int, field: str) -> None:
    if s.get(Trajectory, trajectory_id) is None:
        raise NotFoundError(f"{field}: trajectory {trajectory_id} not found")


def _user_clause(column: Any, user_id: int | None) -> Any:
    return column.is_(None) if user_id is None else column == user_id


@cache
def _count_label_query() -> Any:
    """``n_labels += 1`` of trajectory ``:tid`` (built once; no ORM session sync needed)."""
    return (
        update(Trajectory)
        .where(Trajectory.id == bindparam("tid"))
        .values(n_labels=Trajectory.n_labels + 1)
        .execution_options(synchronize_session=False)
    )


@cache
def _end_lease_query() -> Any:
    """Delete the lease of ``(:user_id, :tid)`` (Core statement, built once)."""
    return delete(Lease).where(
        Lease.user_id == bindparam("user_id"), Lease.trajectory_id == bindparam("tid")
    )


@cache
def _probe_labels_query() -> Any:
    return select(func.count()).where(
        Label.user_id == bindparam("user_id"),
        Label.trajectory_id == bindparam("tid"),
        Label.deleted_at.is_(None),
        Label.probe.is_(True),
    )


@cache
def _consume_probe_lease_query() -> Any:
    return _end_lease_query().where(Lease.probe.is_(True)).returning(Lease.trajectory_id)


def _claim_probe_slot(s: Session, user_id: int, trajectory_id: int) -> None:
    """Allow a second grade of ``trajectory_id`` by ``user_id`` (their first is stored) only
    as the repeated probe it was handed to them as: consume their probe lease, or raise.

    One live first grade per person and response is held by a unique partial index (under
    races too); a probe grade is the only second one, and never a third.

    Raises
    ------
    ConflictError
        Not handed back as a probe, or the probe was graded already.
    """
    params = {"user_id": user_id, "tid": trajectory_id}
    conn = s.connection()
    graded_twice = bool(conn.execute(_probe_labels_query(), params).scalar())
    if not graded_twice and conn.execute(_consume_probe_lease_query(), params).first():
        return
    raise ConflictError(
        f"trajectory {trajectory_id}: graded by you already; undo or re-grade that label "
        "instead (only a repeated probe is graded twice)"
    )


def _restore_probe_lease(s: Session, row: Label) -> None:
    """An undone probe grade may be given again: its (expired) probe lease comes back."""
    if not row.probe or row.user_id is None:
        return
    s.execute(
        delete(Lease).where(Lease.user_id == row.user_id, Lease.trajectory_id == row.trajectory_id)
    )
    s.add(
        Lease(user_id=row.user_id, trajectory_id=row.trajectory_id, probe=True, expires_at=utcnow())
    )


def _insert_label(s: Session, values: dict[str, Any]) -> Label | None:
    try:
        return insert_ignoring_conflicts(s, Label, values)
    except IntegrityError:  # the only foreign keys left: trajectory and user
        raise NotFoundError(
            f"trajectory_id: trajectory {values['trajectory_id']} not found"
        ) from None


class LabelRepository:
    """Labels (grades 0–10), skips and their training set."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def add(
        self,
        *,
        user_id: int | None,
        trajectory_id: int,
        grade: float,
        client_key: str,
        time_taken_ms: int | None = None,
        kind: LabelKind | str = LabelKind.HUMAN,
    ) -> tuple[LabelRecord, bool]:
        """Store a grade once per (user, client_key); return it and whether it is new.

        ``user_id`` None is for synthetic labels (idempotent by ``client_key`` alone).

        Raises
        ------
        ConflictError
            The key was used before with another trajectory, grade or kind; or this user
            graded the trajectory already and it was not handed back to them as a repeated
            probe (one live first grade per person and response, see :func:`_claim_probe_slot`).
        NotFoundError
            No such trajectory.
        InvalidInputError
            Grade outside 0–10 or not finite, malformed key, negative time.
        """
        kind = LabelKind(kind)
        if not (math.isfinite(grade) and GRADE_MIN <= grade <= GRADE_MAX):
            raise InvalidInputError(f"grade: must be a number in 0..10, got {grade}")
        if time_taken_ms is not None and time_taken_ms < 0:
            raise InvalidInputError("time_taken_ms: must be >= 0")
        _check_key(client_key)
        with self._db.session() as s:

            def find() -> Label | None:
                query = select(Label).where(
                    _user_clause(Label.user_id, user_id), Label.client_key == client_key
                )
                return s.scalar(query)

            values = {
                "trajectory_id": trajectory_id,
                "user_id": user_id,
                "grade": float(grade),
                "kind": kind.value,
                "client_key": client_key,
                "time_taken_ms": time_taken_ms,
                "probe": False,
            }
            # The usual case first, in one statement: a new key and the person's first
            # grade of this response. A conflict is a retry of the key or a second grade.
            inserted = _insert_label(s, values)
            existing = inserted if inserted is not None else find()
            if existing is None and user_id is not None:
                _claim_probe_slot(s, user_id, trajectory_id)
                inserted = _insert_label(s, {**values, "probe": True})
                existing = inserted if inserted is not None else find()
            created = inserted is not None
            if existing is None:  # the conflicting row vanished (undone meanwhile)
                raise ConflictError(f"client_key {client_key!r}: concurrent change, retry")
            if existing.deleted_at is not None:
                raise ConflictError(
                    f"client_key {client_key!r}: label {existing.id} was undone; "
                    "grade again with a new client_key"
                )
            same = (existing.trajectory_id, existing.grade, existing.kind) == (
                trajectory_id,
                float(grade),
                kind.value,
            )
            if not same:
                raise ConflictError(f"client_key {client_key!r} was used for another label")
            if created:
                s.execute(_count_label_query(), {"tid": trajectory_id})
                if user_id is not None:  # the response is graded: its lease has done its work
                    s.connection().execute(
                        _end_lease_query(), {"user_id": user_id, "tid": trajectory_id}
                    )
            return label_record(existing), created

    def get(self, label_id: int, *, include_deleted: bool = False) -> LabelRecord:
        """One label (NotFoundError otherwise, also for an undone one unless asked)."""
        with self._db.session(write=False) as s:
            row = s.get(Label, label_id)
            if row is None or (row.deleted_at is not None and not include_deleted):
                raise NotFoundError(f"label {label_id} not found")
            return label_record(row)

    def delete(
        self, label_id: int, *, user_id: int | None = None, by: int | None = None
    ) -> LabelRecord:
        """Undo a label: mark it deleted (soft), once. With ``user_id``, only that user's.

        The row stays, so a model trained on it still names an existing label; every read
        but :meth:`get` with ``include_deleted`` ignores it. One conditional UPDATE decides
        who undoes it, so of concurrent deletes of one label exactly one succeeds (the
        rest get NotFoundError) and the trajectory's label counter drops once. The undo is
        recorded in the audit trail (who: ``by``, else ``user_id``).

        Returns
        -------
        LabelRecord
            The label as undone (``deleted_at``, ``deleted_by`` set).

        Raises
        ------
        NotFoundError
            No such label, or it was undone already.
        PermissionDeniedError
            ``user_id`` given and the label is another user's.
        """
        actor = by if by is not None else user_id
        with self._db.session() as s:
            undo = update(Label).where(Label.id == label_id, Label.deleted_at.is_(None))
            if user_id is not None:
                undo = undo.where(Label.user_id == user_id)
            won = s.execute(
                undo.values(deleted_at=utcnow(), deleted_by=actor).execution_options(
                    synchronize_session=False
                )
            )
            row = s.get(Label, label_id, populate_existing=True)
            if won.rowcount != 1:  # type: ignore[attr-defined]
                if row is None or row.deleted_at is not None:
                    raise NotFoundError(f"label {label_id} not found")
                raise PermissionDeniedError(f"label {label_id} belongs to another user")
            assert row is not None  # the UPDATE just matched it
            s.execute(
                update(Trajectory)
                .where(Trajectory.id == row.trajectory_id)
                .values(n_labels=Trajectory.n_labels - 1)
                .execution_options(synchronize_session=False)
            )
            _restore_probe_lease(s, row)
            add_event(
                s,
                actor_id=actor,
                action="undo",
                object_kind="label",
                object_id=label_id,
                detail={
                    "trajectory_id": row.trajectory_id,
                    "grade": row.grade,
                    "kind": row.kind,
                    "user_id": row.user_id,
                    "client_key": row.client_key,
                },
            )
            return label_record(row)

    def list(
        self,
        *,
        user_id: int | None = None,
        kind: LabelKind | str | None = None,
        trajectory_id: int | None = None,
    ) -> list[LabelRecord]:
        """Labels by id, optionally filtered."""
        query = select(Label).where(Label.deleted_at.is_(None)).order_by(Label.id)
        if user_id is not None:
            query = query.where(Label.user_id == user_id)
        if kind is not None:
            query = query.where(Label.kind == LabelKind(kind).value)
        if trajectory_id is not None:
            query = query.where(Label.trajectory_id == trajectory_id)
        with self._db.session(write=False) as s:
            return [label_record(r) for r in s.scalars(query)]

    def count(self, *, user_id: int | None = None, human_only: bool = False) -> int:
        """Number of labels (by ``user_id`` if given; only human ones if asked)."""
        query = select(func.count(Label.id)).where(Label.deleted_at.is_(None))
        if user_id is not None:
            query = query.where(Label.user_id == user_id)
        if human_only:
            query = query.where(Label.kind == LabelKind.HUMAN.value)
        with self._db.session(write=False) as s:
            return int(s.scalar(query) or 0)

    def skip(self, *, user_id: int, trajectory_id: int) -> None:
        """Never show ``trajectory_id`` to this user again (idempotent)."""
        with self._db.session() as s:
            _check_trajectory(s, trajectory_id, "trajectory_id")

            def find() -> Skip | None:
                return s.scalar(
                    select(Skip).where(Skip.user_id == user_id, Skip.trajectory_id == trajectory_id)
                )

            insert_once(s, find, lambda: Skip(user_id=user_id, trajectory_id=trajectory_id))

    def skipped(self, *, user_id: int) -> set[int]:
        """Trajectory ids this user skipped."""
        with self._db.session(write=False) as s:
            rows = s.scalars(select(Skip.trajectory_id).where(Skip.user_id == user_id))
            return {int(t) for t in rows}

    def unskip_all(self, *, user_id: int) -> int:
        """Forget this user's skips; return how many."""
        with self._db.session() as s:
            result = s.execute(delete(Skip).where(Skip.user_id == user_id))
            return int(getattr(result, "rowcount", 0) or 0)

    def training_set(
        self,
        *,
        feature_set: str | None = None,
        include_synthetic: bool = True,
    ) -> TrainingSet:
        """All labels joined with their trajectory's features.

        Parameters
        ----------
        feature_set : str or None
            Keep trajectories of this feature set; None takes the most common one.
        include_synthetic : bool
            Whether to keep synthetic (modelled-expert) labels.
        """
        query = (
            select(Label, Trajectory)
            .join(Trajectory, Label.trajectory_id == Trajectory.id)
            .where(Label.deleted_at.is_(None))
            .order_by(Label.id)
        )
        if not include_synthetic:
            query = query.where(Label.kind == LabelKind.HUMAN.value)
        with self._db.session(write=False) as s:
            rows = [(label, traj) for label, traj in s.execute(query)]
        return _training_set(rows, feature_set)


def _training_set(rows: list[tuple[Label, Trajectory]], feature_set: str | None) -> TrainingSet:
    if feature_set is None and rows:
        names = [t.feature_set for _, t in rows]
        feature_set = max(set(names), key=names.count)
    kept = [(lab, t) for lab, t in rows if t.feature_set == feature_set]
    dims = {len(t.features) // 8 for _, t in kept}
    if len(dims) > 1:
        raise ConflictError(f"feature set {feature_set!r} has trajectories of several lengths")
    d = dims.pop() if dims else 0
    features = np.array(
        [arrays.decode(t.features, (d,)) for _, t in kept], dtype=np.float64
    ).reshape(len(kept), d)
    return TrainingSet(
        label_ids=np.array([lab.id for lab, _ in kept], dtype=np.int64),
        trajectory_ids=np.array([t.id for _, t in kept], dtype=np.int64),
        features=features,
        grades=np.array([lab.grade for lab, _ in kept], dtype=np.float64),
        rater_ids=np.array(
            [-1 if lab.user_id is None else lab.user_id for lab, _ in kept], dtype=np.int64
        ),
        kinds=tuple(lab.kind for lab, _ in kept),
        regions=np.array([t.region for _, t in kept], dtype=np.int64),
        feature_set=feature_set or "",
        feature_version=kept[0][1].feature_version if kept else 0,
    )


class ComparisonRepository:
    """Pairwise preferences, idempotent by (user, client_key)."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def add(
        self,
        *,
        user_id: int | None,
        a_id: int,
        b_id: int,
        outcome: Outcome | str,
        client_key: str,
        verdicts: Mapping[str, str] | None = None,
    ) -> tuple[ComparisonRecord, bool]:
        """Store a comparison once per (user, client_key); return it and whether it is new.

        ``verdicts`` optionally says per output (``boost``, ``egr``) which side is better.

        Raises
        ------
        ConflictError, NotFoundError, InvalidInputError
            As for :meth:`LabelRepository.add`; also ``a_id == b_id``.
        """
        try:
            outcome = Outcome(outcome)
        except ValueError:
            raise InvalidInputError(f"outcome: must be a, b or tie, got {outcome!r}") from None
        if a_id == b_id:
            raise InvalidInputError("b_id: must differ from a_id")
        _check_key(client_key)
        checked = _check_verdicts(verdicts)
        with self._db.session() as s:

            def find() -> Comparison | None:
                return s.scalar(
                    select(Comparison).where(
                        _user_clause(Comparison.user_id, user_id),
                        Comparison.client_key == client_key,
                    )
                )

            def make() -> Comparison:
                _check_trajectory(s, a_id, "a_id")
                _check_trajectory(s, b_id, "b_id")
                return Comparison(
                    a_id=a_id,
                    b_id=b_id,
                    user_id=user_id,
                    outcome=outcome.value,
                    client_key=client_key,
                    verdicts=checked,
                )

            existing, created = insert_once(s, find, make)
            if (existing.a_id, existing.b_id, existing.outcome) != (a_id, b_id, outcome.value):
                raise ConflictError(f"client_key {client_key!r} was used for another comparison")
            return _comparison_record(existing), created

    def list(self, *, user_id: int | None = None) -> list[ComparisonRecord]:
        """Comparisons by id (of ``user_id`` if given)."""
        query = select(Comparison).order_by(Comparison.id)
        if user_id is not None:
            query = query.where(Comparison.user_id == user_id)
        with self._db.session(write=False) as s:
            return [_comparison_record(r) for r in s.scalars(query)]
