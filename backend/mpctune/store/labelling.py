"""Queries of the labelling queue: a calibrator's first unseen response, repeated-probe
candidates, leases, pairs to compare, and the stored active-learning rankings.

What to hand out, in which order and when (the policy) is :mod:`mpctune.labelling`'s; this
module reads and writes the rows, each lookup an index scan that stops at the first hit:

- unseen: not graded nor skipped by the calibrator, and not leased to them now;
- ranked order: ``query_ranks`` of one ranking (``ix_query_ranks_ranking_id_rank``);
- cold-start order: least-graded first, then round-robin over regions (each trajectory has
  a per-region sequence number), then id — the index ``ix_trajectories_cold_order``.

A lease is one row per (calibrator, trajectory), held by one client session: taking one
succeeds when there is none, the previous one has expired, or the same session holds it, so
of two sessions racing for one response exactly one gets it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from functools import cache, lru_cache
from typing import Any, cast

import numpy as np
from sqlalchemy import and_, bindparam, exists, func, literal, or_, select
from sqlalchemy.dialects.postgresql import insert as postgresql_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.sql.elements import ColumnElement

from mpctune.store import arrays
from mpctune.store.database import insert_once
from mpctune.store.models import (
    Comparison,
    CostModel,
    Label,
    Lease,
    QueryRank,
    QueryRanking,
    Skip,
    Trajectory,
)
from mpctune.store.records import FloatArray, TrajectoryRecord
from mpctune.store.store import Store
from mpctune.store.trajectories import trajectory_record

PAIR_CANDIDATES = 20


@dataclass(frozen=True)
class QueueState:
    """What ``/labelling/next`` needs to know first, read in one statement."""

    ranking_id: int | None
    """The ranking of the latest cost model and pool, if one is stored."""
    model_id: int | None
    """The latest cost model (None: no model yet)."""
    max_trajectory_id: int | None
    """The newest trajectory (a new one means a new pool)."""
    mine: int
    """Live labels by this user."""
    total: int
    """Live labels by everyone."""

    @property
    def ranking_due(self) -> bool:
        """A model and a pool exist but the pool is not ranked for them yet."""
        return (
            self.ranking_id is None
            and self.model_id is not None
            and self.max_trajectory_id is not None
        )


def _live() -> Any:
    """Labels not undone (undo is a soft delete, see ``LabelRepository.delete``)."""
    return Label.deleted_at.is_(None)


def _counts_columns() -> tuple[Any, Any]:
    mine = select(func.count(Label.id)).where(_live(), Label.user_id == bindparam("user_id"))
    total = select(func.count(Label.id)).where(_live())
    return mine.scalar_subquery(), total.scalar_subquery()


@cache
def _counts_query() -> Any:
    return select(*_counts_columns())


def label_counts(store: Store, *, user_id: int) -> tuple[int, int]:
    """(live labels by this user, live labels by everyone), in one round trip."""
    with store.database.session(write=False) as s:
        row = s.execute(_counts_query(), {"user_id": user_id}).one()
        return int(row[0] or 0), int(row[1] or 0)


def _ranking_columns() -> tuple[Any, Any, Any]:
    model_id = select(func.max(CostModel.id)).scalar_subquery()
    max_tid = select(func.max(Trajectory.id)).scalar_subquery()
    ranking = (
        select(QueryRanking.id)
        .where(QueryRanking.cost_model_id == model_id, QueryRanking.max_trajectory_id == max_tid)
        .scalar_subquery()
    )
    return ranking, model_id, max_tid


@cache
def _state_query() -> Any:
    return select(*_ranking_columns(), *_counts_columns())


def queue_state(store: Store, *, user_id: int) -> QueueState:
    """Ranking state and the user's and everyone's label counts, in one statement."""
    with store.database.session(write=False) as s:
        row = s.execute(_state_query(), {"user_id": user_id}).one()
        return QueueState(row[0], row[1], row[2], int(row[3] or 0), int(row[4] or 0))


def _leased(trajectory_id: Any, *, by_holder: bool) -> Any:
    """``trajectory_id`` is leased to ``:user_id`` until after ``:now`` by a session other
    than ``:holder`` (with ``by_holder``; without, by any session)."""
    clauses = [
        Lease.user_id == bindparam("user_id"),
        Lease.trajectory_id == trajectory_id,
        Lease.expires_at > bindparam("now"),
    ]
    if by_holder:
        clauses.append(or_(Lease.holder == "", Lease.holder != bindparam("holder")))
    return exists().where(*clauses)


def _unseen(*, by_holder: bool) -> Any:
    """Not graded nor skipped by the user bound as ``:user_id``, nor leased to another of
    their sessions now."""
    user: Any = bindparam("user_id")
    graded = exists().where(_live(), Label.user_id == user, Label.trajectory_id == Trajectory.id)
    skipped = exists().where(Skip.user_id == user, Skip.trajectory_id == Trajectory.id)
    return and_(~graded, ~skipped, ~_leased(Trajectory.id, by_holder=by_holder))


def _cold_order() -> tuple[Any, ...]:
    return (Trajectory.n_labels, Trajectory.region_seq, Trajectory.region, Trajectory.id)


@cache
def _probe_query(*, by_region: bool, by_holder: bool) -> Any:
    """The user's oldest response graded exactly once, not skipped and not leased now."""
    user: Any = bindparam("user_id")
    skipped = exists().where(Skip.user_id == user, Skip.trajectory_id == Label.trajectory_id)
    query = (
        select(Label.trajectory_id)
        .join(Trajectory, Trajectory.id == Label.trajectory_id)
        .where(
            _live(), Label.user_id == user, ~skipped, ~_leased(Trajectory.id, by_holder=by_holder)
        )
        .group_by(Label.trajectory_id)
        .having(func.count(Label.id) == 1)
        .order_by(func.min(Label.id))
        .limit(1)
    )
    if by_region:
        query = query.where(Trajectory.region == bindparam("region"))
    return query


def probe_candidate(
    store: Store, *, user_id: int, region: int | None, now: datetime, holder: str = ""
) -> TrajectoryRecord | None:
    """The response to show ``user_id`` (session ``holder``) again as a repeated probe, or
    None."""
    params: dict[str, Any] = {"user_id": user_id, "now": now, "holder": holder}
    if region is not None:
        params["region"] = region
    with store.database.session(write=False) as s:
        query = _probe_query(by_region=region is not None, by_holder=bool(holder))
        tid = s.scalar(query, params)
        row = None if tid is None else s.get(Trajectory, tid)
        return None if row is None else trajectory_record(row)


@cache
def _unseen_query(*, ranked: bool, by_region: bool, excluding: bool, by_holder: bool) -> Any:
    """The first-unseen statement for one combination of filters, built once (statement
    construction and cache-key generation dominate the cost of these small queries).

    Parameters bound at execution: ``user_id``, ``now``, and ``region``, ``exclude`` (a
    list), ``ranking_id``, ``holder`` as the flags require.
    """
    query = select(Trajectory).where(_unseen(by_holder=by_holder))
    if by_region:
        query = query.where(Trajectory.region == bindparam("region"))
    if excluding:
        query = query.where(Trajectory.id.not_in(bindparam("exclude", expanding=True)))
    if ranked:
        return (
            query.join(QueryRank, QueryRank.trajectory_id == Trajectory.id)
            .where(QueryRank.ranking_id == bindparam("ranking_id"))
            .order_by(QueryRank.rank)
            .limit(1)
        )
    return query.order_by(*_cold_order()).limit(1)


def first_unseen(
    store: Store,
    *,
    user_id: int,
    region: int | None,
    ranking_id: int | None,
    exclude: Sequence[int],
    now: datetime,
    holder: str = "",
) -> TrajectoryRecord | None:
    """The first response ``user_id`` has not seen (nor holds a lease on at ``now`` in a
    session other than ``holder``): in the ranking's order when ``ranking_id`` is given,
    then in cold-start order."""
    params: dict[str, Any] = {"user_id": user_id, "now": now, "holder": holder}
    if region is not None:
        params["region"] = region
    if exclude:
        params["exclude"] = list(exclude)
    flags = {"by_region": region is not None, "excluding": bool(exclude), "by_holder": bool(holder)}
    with store.database.session(write=False) as s:
        row = None
        if ranking_id is not None:
            query = _unseen_query(ranked=True, **flags)
            row = s.scalar(query, {**params, "ranking_id": ranking_id})
        if row is None:
            row = s.scalar(_unseen_query(ranked=False, **flags), params)
        return None if row is None else trajectory_record(cast(Trajectory, row))


@lru_cache(maxsize=4)
def _claim_statement(dialect: str, *, by_holder: bool) -> Any:
    insert = postgresql_insert if dialect == "postgresql" else sqlite_insert
    statement = insert(Lease).values(
        user_id=bindparam("user_id"),
        trajectory_id=bindparam("trajectory_id"),
        probe=bindparam("probe"),
        expires_at=bindparam("until"),
        holder=bindparam("holder"),
    )
    free: Any = Lease.expires_at <= bindparam("now")
    if by_holder:  # the session holding it may take it again
        free = or_(free, Lease.holder == bindparam("holder"))
    excluded = statement.excluded
    return statement.on_conflict_do_update(
        index_elements=[Lease.user_id, Lease.trajectory_id],
        set_={
            "probe": excluded.probe,
            "expires_at": excluded.expires_at,
            "holder": excluded.holder,
        },
        where=free,
    ).returning(Lease.trajectory_id)


def claim_lease(
    store: Store,
    *,
    user_id: int,
    trajectory_id: int,
    probe: bool,
    until: datetime,
    now: datetime,
    holder: str = "",
) -> bool:
    """Lease ``trajectory_id`` to ``user_id``'s session ``holder`` until ``until``; False if
    another of their sessions holds an unexpired lease on it (it got it first). A client
    naming no session (``holder`` '') is never handed again what it holds.

    One ``INSERT … ON CONFLICT DO UPDATE … WHERE expired``: atomic on both databases. On
    PostgreSQL the enclosing transaction commits without waiting for the WAL flush
    (``synchronous_commit = off``): call it in a transaction that writes nothing else.
    """
    with store.database.session() as s:
        statement = _claim_statement(s.get_bind().dialect.name, by_holder=bool(holder))
        params = {
            "user_id": user_id,
            "trajectory_id": trajectory_id,
            "probe": probe,
            "until": until,
            "now": now,
            "holder": holder,
        }
        conn = s.connection()
        if conn.dialect.name == "postgresql":
            # A lease is advisory (a crash that loses one only lets another session show
            # that response too, and the one-grade rule still holds): no wait for the WAL
            # flush at commit, which would otherwise dominate /labelling/next.
            conn.exec_driver_sql("SET LOCAL synchronous_commit = off")
        # Core execution: the ORM's bulk-insert path costs more than the statement here.
        return conn.execute(statement, params).first() is not None


def _compared(user_id: int, a_id: Any, b_id: Any) -> Any:
    return exists().where(
        Comparison.user_id == user_id,
        or_(
            and_(Comparison.a_id == a_id, Comparison.b_id == b_id),
            and_(Comparison.a_id == b_id, Comparison.b_id == a_id),
        ),
    )


def next_pair(
    store: Store, *, user_id: int, region: int | None = None, exclude: Sequence[int] = ()
) -> tuple[TrajectoryRecord, TrajectoryRecord] | None:
    """Two trajectories of one region this user has not compared yet, or None.

    The first is taken in cold-start order among the user's non-skipped trajectories; the
    second is the least-graded other trajectory of its region not yet paired with it.
    Trajectories in ``exclude`` are on neither side (a client drawing the next pair ahead
    excludes the pair on screen).
    """
    skipped: ColumnElement[bool] = exists().where(
        Skip.user_id == user_id, Skip.trajectory_id == Trajectory.id
    )
    if exclude:
        skipped = or_(skipped, Trajectory.id.in_(list(exclude)))
    with store.database.session(write=False) as s:
        first = select(Trajectory.id, Trajectory.region).where(~skipped)
        if region is not None:
            first = first.where(Trajectory.region == region)
        for a_id, a_region in s.execute(first.order_by(*_cold_order()).limit(PAIR_CANDIDATES)):
            b_query = (
                select(Trajectory)
                .where(
                    Trajectory.region == a_region,
                    Trajectory.id != a_id,
                    ~skipped,
                    ~_compared(user_id, literal(a_id), Trajectory.id),
                )
                .order_by(*_cold_order())
                .limit(1)
            )
            b = s.scalar(b_query)
            if b is not None:
                a = s.get(Trajectory, a_id)
                assert a is not None  # just selected in this transaction
                return trajectory_record(a), trajectory_record(b)
    return None


@cache
def _ranking_query() -> Any:
    return select(*_ranking_columns())


def ranking_state(store: Store) -> tuple[int | None, int | None, int | None]:
    """(ranking id or None, latest cost model id, max trajectory id), in one round trip."""
    with store.database.session(write=False) as s:
        row = s.execute(_ranking_query()).one()
        return row[0], row[1], row[2]


def pool_features(
    store: Store, *, feature_set: str, n_features: int
) -> tuple[list[int], FloatArray]:
    """Ids and feature rows (n, ``n_features``) of the pool's trajectories of one feature set
    (trajectories of another length are left out)."""
    with store.database.session(write=False) as s:
        rows = s.execute(
            select(Trajectory.id, Trajectory.features).where(Trajectory.feature_set == feature_set)
        ).all()
    kept = [(int(i), blob) for i, blob in rows if len(blob) == 8 * n_features]
    features = np.array([arrays.decode(b, (n_features,)) for _, b in kept], dtype=np.float64)
    return [i for i, _ in kept], features.reshape(len(kept), n_features)


def store_ranking(
    store: Store, *, model_id: int, max_trajectory_id: int, ordered_ids: Sequence[int]
) -> int:
    """Store the pool's order for (model, pool) once; the id of the stored ranking (the
    first one stored wins when two processes race)."""
    with store.database.session() as s:

        def find() -> QueryRanking | None:
            return s.scalar(
                select(QueryRanking).where(
                    QueryRanking.cost_model_id == model_id,
                    QueryRanking.max_trajectory_id == max_trajectory_id,
                )
            )

        ranking, created = insert_once(
            s,
            find,
            lambda: QueryRanking(cost_model_id=model_id, max_trajectory_id=max_trajectory_id),
        )
        if created:
            s.add_all(
                QueryRank(ranking_id=ranking.id, trajectory_id=tid, rank=rank)
                for rank, tid in enumerate(ordered_ids)
            )
        return ranking.id
