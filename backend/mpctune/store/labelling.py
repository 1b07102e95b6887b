"""Labelling service: which trajectory a calibrator grades next, pairs to compare, progress.

Selection order, per calibrator (never an item they graded or skipped, except probes):

1. Repeated probe: after every :data:`PROBE_EVERY` grades, one trajectory the calibrator
   graded exactly once comes back (oldest first), so their self-consistency can be measured.
2. Active learning, once a cost model exists: the pool ranked by
   :func:`mpctune.expert.select_queries` with the latest model's ensemble (a shortlist of
   :data:`ACTIVE_SHORTLIST`), then by the ensemble's disagreement, most uncertain first.
   The ranking is computed once per (cost model, pool) and stored in ``query_ranks``,
   so serving it is one indexed query whatever the number of labels.
3. Cold start (no model, or trajectories the model cannot score): least-graded first, then
   round-robin over regions (each trajectory has a per-region sequence number), then id —
   the order of the index ``ix_trajectories_cold_order``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache
from typing import Any, cast

import numpy as np
from sqlalchemy import and_, bindparam, exists, func, literal, or_, select
from sqlalchemy.orm import Session
from sqlalchemy.sql.elements import ColumnElement

from mpctune.errors import MpctuneError
from mpctune.store import arrays
from mpctune.store.database import insert_once
from mpctune.store.models import (
    Comparison,
    CostModel,
    Label,
    QueryRank,
    QueryRanking,
    Skip,
    Trajectory,
)
from mpctune.store.records import FloatArray, TrajectoryRecord
from mpctune.store.store import Store
from mpctune.store.trajectories import trajectory_record

_log = logging.getLogger(__name__)

PROBE_EVERY = 10
LABELS_NEEDED_FOR_MODEL = 10
PAIR_CANDIDATES = 20
ACTIVE_SHORTLIST = 200


@dataclass(frozen=True)
class LabellingProgress:
    """Counts shown beside the grading page."""

    graded_by_me: int
    graded_total: int
    needed_for_model: int


@dataclass(frozen=True)
class NextItem:
    """A trajectory to show, whether it is a repeated probe, and the grader's progress."""

    trajectory: TrajectoryRecord
    probe: bool
    progress: LabellingProgress


def _live() -> Any:
    """Labels not undone (undo is a soft delete, see ``LabelRepository.delete``)."""
    return Label.deleted_at.is_(None)


@cache
def _counts_query() -> Any:
    mine = select(func.count(Label.id)).where(_live(), Label.user_id == bindparam("user_id"))
    total = select(func.count(Label.id)).where(_live())
    return select(mine.scalar_subquery(), total.scalar_subquery())


def _counts(s: Session, user_id: int) -> tuple[int, int]:
    """(labels by this user, all labels) in one round trip."""
    row = s.execute(_counts_query(), {"user_id": user_id}).one()
    return int(row[0] or 0), int(row[1] or 0)


def _progress(mine: int, total: int, needed: int) -> LabellingProgress:
    return LabellingProgress(mine, total, max(0, needed - total))


def progress(
    store: Store, *, user_id: int, needed: int = LABELS_NEEDED_FOR_MODEL
) -> LabellingProgress:
    """How many grades this user and everyone gave, and how many more of ``needed`` are
    missing before a cost model can be trained."""
    with store.database.session(write=False) as s:
        return _progress(*_counts(s, user_id), needed)


def _unseen() -> Any:
    """Not graded nor skipped by the user bound as ``:user_id``."""
    user: Any = bindparam("user_id")
    graded = exists().where(_live(), Label.user_id == user, Label.trajectory_id == Trajectory.id)
    skipped = exists().where(Skip.user_id == user, Skip.trajectory_id == Trajectory.id)
    return and_(~graded, ~skipped)


def _cold_order() -> tuple[Any, ...]:
    return (Trajectory.n_labels, Trajectory.region_seq, Trajectory.region, Trajectory.id)


def _probe(s: Session, user_id: int, region: int | None, n_mine: int) -> Trajectory | None:
    if n_mine < PROBE_EVERY or n_mine % PROBE_EVERY != 0:
        return None
    skipped = exists().where(Skip.user_id == user_id, Skip.trajectory_id == Label.trajectory_id)
    query = (
        select(Label.trajectory_id)
        .where(_live(), Label.user_id == user_id, ~skipped)
        .group_by(Label.trajectory_id)
        .having(func.count(Label.id) == 1)
        .order_by(func.min(Label.id))
        .limit(1)
    )
    if region is not None:
        query = query.join(Trajectory, Trajectory.id == Label.trajectory_id).where(
            Trajectory.region == region
        )
    tid = s.scalar(query)
    return None if tid is None else s.get(Trajectory, tid)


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
def _current_ranking_query() -> Any:
    return select(*_ranking_columns())


@cache
def _state_query() -> Any:
    """Ranking state and the user's/everyone's label counts, in one statement."""
    mine = select(func.count(Label.id)).where(_live(), Label.user_id == bindparam("user_id"))
    total = select(func.count(Label.id)).where(_live())
    return select(*_ranking_columns(), mine.scalar_subquery(), total.scalar_subquery())


def _current_ranking(s: Session) -> tuple[int | None, int | None, int | None]:
    """(ranking id or None, latest cost model id, max trajectory id), in one round trip."""
    row = s.execute(_current_ranking_query()).one()
    return row[0], row[1], row[2]


def _ranking_is_due(state: tuple[int | None, int | None, int | None]) -> bool:
    ranking_id, model_id, max_tid = state
    return ranking_id is None and model_id is not None and max_tid is not None


@cache
def _unseen_query(*, ranked: bool, by_region: bool, excluding: bool) -> Any:
    """The first-unseen statement for one combination of filters, built once (statement
    construction and cache-key generation dominate the cost of these small queries).

    Parameters bound at execution: ``user_id``, and ``region``, ``exclude`` (a list),
    ``ranking_id`` as the flags require.
    """
    query = select(Trajectory).where(_unseen())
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


def _first_unseen(
    s: Session,
    user_id: int,
    region: int | None,
    ranking_id: int | None,
    exclude: Sequence[int],
) -> Trajectory | None:
    """Walk the ranking index (ranking_id, rank), then the cold-start index, to the first
    trajectory this user has not seen: each is an index scan that stops at the first hit."""
    params: dict[str, Any] = {"user_id": user_id}
    if region is not None:
        params["region"] = region
    if exclude:
        params["exclude"] = list(exclude)
    flags = {"by_region": region is not None, "excluding": bool(exclude)}
    if ranking_id is not None:
        row = s.scalar(_unseen_query(ranked=True, **flags), {**params, "ranking_id": ranking_id})
        if row is not None:
            return cast(Trajectory, row)
    found = s.scalar(_unseen_query(ranked=False, **flags), params)
    return cast(Trajectory | None, found)


def next_item(
    store: Store,
    *,
    user_id: int,
    region: int | None = None,
    exclude: Sequence[int] = (),
    needed: int = LABELS_NEEDED_FOR_MODEL,
) -> NextItem | None:
    """The trajectory ``user_id`` should grade next (module docstring), or None if done.

    Parameters
    ----------
    store : Store
    user_id : int
        The calibrator.
    region : int or None
        Restrict to one operating region (0..11).
    exclude : sequence of int
        Trajectory ids not to hand out now (already on the client's screen or prefetched).
    needed : int
        Labels a cost model needs (for :attr:`NextItem.progress`).
    """
    with store.database.session(write=False) as s:
        row = s.execute(_state_query(), {"user_id": user_id}).one()
        state, mine, total = (row[0], row[1], row[2]), int(row[3] or 0), int(row[4] or 0)
        if not _ranking_is_due(state):
            return _select(s, user_id, region, exclude, state[0], _progress(mine, total, needed))
    ranking_id = ensure_ranking(store)
    with store.database.session(write=False) as s:
        counts = _progress(*_counts(s, user_id), needed)
        return _select(s, user_id, region, exclude, ranking_id, counts)


def _select(
    s: Session,
    user_id: int,
    region: int | None,
    exclude: Sequence[int],
    ranking_id: int | None,
    counts: LabellingProgress,
) -> NextItem | None:
    mine = counts.graded_by_me
    probe = _probe(s, user_id, region, mine)
    if probe is not None and probe.id not in exclude:
        return NextItem(trajectory_record(probe), probe=True, progress=counts)
    row = _first_unseen(s, user_id, region, ranking_id, exclude)
    return None if row is None else NextItem(trajectory_record(row), False, counts)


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


def _rank_pool(model_bytes: bytes, features: FloatArray, seed: int) -> np.ndarray[Any, Any]:
    """Order of the pool rows (most informative first) under the cost model's ensemble.

    The first :data:`ACTIVE_SHORTLIST` come from :func:`mpctune.expert.select_queries`
    (disagreement kept diverse); the rest follow by ensemble disagreement, most uncertain
    first, ties broken at random (``seed``).
    """
    from mpctune.costmodel import CostModel as LearnedCost
    from mpctune.expert import select_queries

    model = LearnedCost.from_bytes(model_bytes)
    rng = np.random.default_rng(seed)
    spread = model.predict_with_uncertainty(features).std
    by_spread = np.lexsort((rng.random(len(features)), -spread))
    k = min(len(features), ACTIVE_SHORTLIST)
    chosen = np.asarray(select_queries(features, model, k, rng), dtype=np.int64)
    rest = by_spread[~np.isin(by_spread, chosen)]
    return np.concatenate([chosen, rest])


def _pool_features(s: Session, feature_set: str, n_features: int) -> tuple[list[int], FloatArray]:
    rows = s.execute(
        select(Trajectory.id, Trajectory.features).where(Trajectory.feature_set == feature_set)
    ).all()
    kept = [(int(i), blob) for i, blob in rows if len(blob) == 8 * n_features]
    features = np.array([arrays.decode(b, (n_features,)) for _, b in kept], dtype=np.float64)
    return [i for i, _ in kept], features.reshape(len(kept), n_features)


def ensure_ranking(store: Store) -> int | None:
    """Id of the active-learning ranking for the latest cost model and pool (None: cold start).

    Computed at most once per (cost model, pool) across threads and processes; a model that
    cannot be loaded or score the pool leaves cold-start order in force (logged).
    """
    db = store.database
    with db.session(write=False) as s:
        state = _current_ranking(s)
    if not _ranking_is_due(state):
        return state[0]
    with db.lock:
        with db.session(write=False) as s:
            state = _current_ranking(s)
            ranking_id, model_id, max_tid = state
            if not _ranking_is_due(state) or model_id is None or max_tid is None:
                return ranking_id
            model = s.get(CostModel, model_id)
            assert model is not None  # max(id) of this table, same transaction
            artifact, feature_set = bytes(model.artifact), model.feature_set
            n_features = _n_features(artifact)
            ids, features = _pool_features(s, feature_set, n_features) if n_features else ([], None)
        order = _safe_rank(artifact, features, model_id)
        return _store_ranking(store, model_id, max_tid, [ids[i] for i in order])


def _n_features(artifact: bytes) -> int:
    try:
        from mpctune.costmodel import CostModel as LearnedCost

        return LearnedCost.from_bytes(artifact).n_features
    except (MpctuneError, ValueError, KeyError) as exc:
        _log.warning("cost model artifact unusable for active learning: %s", exc)
        return 0


def _safe_rank(artifact: bytes, features: FloatArray | None, seed: int) -> list[int]:
    if features is None or len(features) == 0:
        return []
    try:
        return [int(i) for i in _rank_pool(artifact, features, seed)]
    except (MpctuneError, ValueError, TypeError) as exc:
        _log.warning("active-learning ranking failed, cold-start order kept: %s", exc)
        return []


def _store_ranking(store: Store, model_id: int, max_tid: int, ordered_ids: list[int]) -> int:
    with store.database.session() as s:

        def find() -> QueryRanking | None:
            return s.scalar(
                select(QueryRanking).where(
                    QueryRanking.cost_model_id == model_id,
                    QueryRanking.max_trajectory_id == max_tid,
                )
            )

        ranking, created = insert_once(
            s, find, lambda: QueryRanking(cost_model_id=model_id, max_trajectory_id=max_tid)
        )
        if created:
            s.add_all(
                QueryRank(ranking_id=ranking.id, trajectory_id=tid, rank=rank)
                for rank, tid in enumerate(ordered_ids)
            )
        return ranking.id
