"""What a feedback campaign stores: its round-by-round state, its items, their answers.

A campaign is a job (kind ``campaign``); its state document — rounds, their child jobs,
the items each round put in front of the calibrators, per-region status — is one JSON value
under ``campaign.<job id>`` in ``app_values`` (one writer: the campaign's own workflow and
tasks, one after the other), so no table of its own is needed.  Its items are ordinary
trajectories (``job_id`` = the campaign, keys ``campaign<job>:r<round>:...``), which is
why the Grade and Compare pages show them without any change:

- :func:`add_round_items` stores a round's trajectories and, in the same transaction, the
  active-learning ranking of the new pool with the round's grade items first (the Grade
  page serves the ranking of the latest cost model and pool, :mod:`mpctune.store.labelling`);
  the items also get per-region sequence numbers below every other trajectory's, so the
  cold-start order — the Compare page's — starts with them (compare items first).
- :func:`answer_counts` counts the human grades and comparisons given on them;
  :func:`send_back` moves an answered compare item to the back of the Compare page's order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, or_, select

from mpctune.store.database import insert_once
from mpctune.store.models import Comparison, CostModel, Label, QueryRank, QueryRanking, Trajectory
from mpctune.store.records import JSONDict, TrajectoryIn
from mpctune.store.store import Store
from mpctune.store.trajectories import _encode_row


def state_key(job_id: int) -> str:
    """The ``app_values`` key of campaign ``job_id``'s state."""
    return f"campaign.{int(job_id)}"


def load_state(store: Store, job_id: int) -> JSONDict | None:
    """The campaign's state document, or None before its first write."""
    found = store.app_values.get(state_key(job_id))
    return None if found is None else dict(found.value)


def pending_pairs(store: Store) -> list[tuple[int, int, int]]:
    """``(item, against, region)`` of every running campaign's unanswered compare items of
    its current round: the pairs the Compare page should offer before any other."""
    from mpctune.store.records import JobStatus

    out: list[tuple[int, int, int]] = []
    for job in store.jobs.list(kind="campaign", status=JobStatus.RUNNING):
        state = load_state(store, job.id)
        rounds = [] if state is None else state.get("rounds") or []
        current = rounds[-1] if rounds else None
        if current is None or current.get("phase") != "waiting":
            continue
        wanted = [
            (int(i["trajectory_id"]), int(i["against"]), int(i["region"]))
            for i in current.get("items") or []
            if i.get("kind") == "compare" and i.get("against") is not None
        ]
        if not wanted:
            continue
        answers = answer_counts(store, [a for a, _, _ in wanted])
        out.extend(w for w in wanted if answers.compared(w[0]) == 0)
    return out


def save_state(store: Store, job_id: int, state: JSONDict) -> None:
    """Replace the campaign's state document."""
    store.app_values.put(state_key(job_id), state, user_id=None)


def _ranked_order(s: Any, model_id: int, exclude: set[int]) -> list[int]:
    """The pool in the newest stored ranking of ``model_id`` (then cold-start order)."""
    newest = s.scalar(
        select(QueryRanking.id)
        .where(QueryRanking.cost_model_id == model_id)
        .order_by(QueryRanking.max_trajectory_id.desc())
        .limit(1)
    )
    order: list[int] = []
    if newest is not None:
        order = [
            int(t)
            for t in s.scalars(
                select(QueryRank.trajectory_id)
                .where(QueryRank.ranking_id == newest)
                .order_by(QueryRank.rank)
            )
        ]
    seen = set(order) | exclude
    rest = s.scalars(
        select(Trajectory.id).order_by(
            Trajectory.n_labels, Trajectory.region_seq, Trajectory.region, Trajectory.id
        )
    )
    return [t for t in order if t not in exclude] + [int(t) for t in rest if int(t) not in seen]


def _put_first(s: Any, first: Sequence[int], held: Sequence[int] = ()) -> bool:
    """Store the ranking of (latest model, pool) with ``first`` ahead and ``held`` left out
    (the Grade page reaches those only once the ranking is used up); False if one exists."""
    model_id = s.scalar(select(func.max(CostModel.id)))
    max_tid = s.scalar(select(func.max(Trajectory.id)))
    if model_id is None or max_tid is None:
        return False

    def find() -> QueryRanking | None:
        found: QueryRanking | None = s.scalar(
            select(QueryRanking).where(
                QueryRanking.cost_model_id == model_id, QueryRanking.max_trajectory_id == max_tid
            )
        )
        return found

    ranking, created = insert_once(
        s, find, lambda: QueryRanking(cost_model_id=model_id, max_trajectory_id=max_tid)
    )
    if created:
        ordered = list(dict.fromkeys(first)) + _ranked_order(
            s, int(model_id), set(first) | set(held)
        )
        s.add_all(
            QueryRank(ranking_id=ranking.id, trajectory_id=tid, rank=rank)
            for rank, tid in enumerate(ordered)
        )
    return created


def add_round_items(
    store: Store,
    items: Sequence[TrajectoryIn],
    *,
    grade_first: Sequence[str],
    compare_only: Sequence[str] = (),
) -> list[int]:
    """Store a round's trajectories (idempotent by key) and put them first for the pages.

    Parameters
    ----------
    store : Store
    items : sequence of TrajectoryIn
        The round's responses, each with a unique ``key``; in the order the Compare page
        should offer them (its cold-start order).
    grade_first : sequence of str
        Keys of the items the Grade page should serve first, in order.
    compare_only : sequence of str
        Keys of items only to compare: left out of the ranking, so that a grade (which
        would move them back in the Compare page's least-graded-first order) comes last.

    Returns
    -------
    list of int
        Trajectory ids of ``items``, in order (the stored ones for keys seen before).
    """
    with store.database.session() as s:
        keys = [str(i.key) for i in items]
        found = s.execute(select(Trajectory.key, Trajectory.id).where(Trajectory.key.in_(keys)))
        ids = {str(k): int(i) for k, i in found}
        lowest = s.scalar(select(func.min(Trajectory.region_seq)))
        seq = (0 if lowest is None else int(lowest)) - len(items) - 1
        for offset, item in enumerate(items):
            if str(item.key) in ids:
                continue
            row = _encode_row(item, seq + offset)
            s.add(row)
            s.flush()
            ids[str(item.key)] = row.id
        _put_first(s, [ids[k] for k in grade_first], [ids[k] for k in compare_only])
        return [ids[k] for k in keys]


def keep_first(store: Store, grade_ids: Sequence[int], compare_ids: Sequence[int] = ()) -> bool:
    """Rank the current (model, pool) as :func:`add_round_items` does, unless that ranking
    exists already (a new model or pool since the round started); True if written."""
    with store.database.session() as s:
        return _put_first(s, list(grade_ids), list(compare_ids))


def send_back(store: Store, trajectory_ids: Sequence[int]) -> None:
    """Move answered compare items behind every other trajectory in the cold-start order.

    The Compare page pairs the first trajectory of that order with others of its region, and
    a comparison leaves a response's place unchanged: without this, the round's first
    compare item would be paired again and again while the others wait.
    """
    ids = [int(t) for t in trajectory_ids]
    if not ids:
        return
    with store.database.session() as s:
        top = int(s.scalar(select(func.max(Trajectory.region_seq))) or 0)
        for k, tid in enumerate(sorted(ids)):
            row = s.get(Trajectory, tid)
            if row is not None:
                row.region_seq = top + 1 + k


@dataclass(frozen=True)
class Answers:
    """Human answers given on some trajectories.

    Attributes
    ----------
    grades : list of (trajectory id, grade, user id, label id)
        Live (not undone) human labels, oldest first.
    comparisons : list of (a id, b id, outcome, user id, created_at ISO string)
        Human comparisons with at least one side among the trajectories, oldest first.
    """

    grades: list[tuple[int, float, int, int]]
    comparisons: list[tuple[int, int, str, int, str]]

    def graded(self, trajectory_id: int) -> int:
        """Grades given on one trajectory."""
        return sum(1 for g in self.grades if g[0] == trajectory_id)

    def compared(self, trajectory_id: int) -> int:
        """Comparisons with this trajectory on one side."""
        return sum(1 for c in self.comparisons if trajectory_id in (c[0], c[1]))


def answer_counts(store: Store, trajectory_ids: Sequence[int]) -> Answers:
    """Human grades and comparisons on ``trajectory_ids`` (see :class:`Answers`)."""
    ids = sorted({int(t) for t in trajectory_ids})
    if not ids:
        return Answers([], [])
    with store.database.session(write=False) as s:
        labels = s.execute(
            select(Label.trajectory_id, Label.grade, Label.user_id, Label.id)
            .where(
                Label.trajectory_id.in_(ids),
                Label.deleted_at.is_(None),
                Label.user_id.is_not(None),
                Label.kind == "human",
            )
            .order_by(Label.id)
        ).all()
        comparisons = s.execute(
            select(
                Comparison.a_id,
                Comparison.b_id,
                Comparison.outcome,
                Comparison.user_id,
                Comparison.created_at,
            )
            .where(
                or_(Comparison.a_id.in_(ids), Comparison.b_id.in_(ids)),
                Comparison.user_id.is_not(None),
            )
            .order_by(Comparison.id)
        ).all()
    return Answers(
        [(int(t), float(g), int(u or 0), int(i)) for t, g, u, i in labels],
        [(int(a), int(b), str(o), int(u or 0), c.isoformat()) for a, b, o, u, c in comparisons],
    )
