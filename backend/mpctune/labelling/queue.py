"""What a calibrator grades next, and their progress.

Selection order, per calibrator (never an item they graded, skipped, or hold a lease on in
another session, except probes):

1. Repeated probe: after every :data:`PROBE_EVERY` grades, one trajectory the calibrator
   graded exactly once comes back (oldest first), so their self-consistency can be measured.
2. Active learning, once a cost model exists and the pool is ranked for it: the stored
   ranking of :mod:`mpctune.labelling.ranking` (one indexed query whatever the number of
   labels).
3. Cold start (no model, a ranking not computed yet, or trajectories the model cannot
   score): least-graded first, then round-robin over regions, then id.

The request path never runs the cost model: until the worker (or :func:`ensure_ranking`
called off the request path) has ranked the pool for the latest model, cold-start order
is served and :attr:`NextItem.ranking_due` says so.

Every item handed out is leased to the calibrator's session (the client names it) for
:data:`LEASE_SECONDS`, so two of their sessions (tabs, devices) get different responses, while
a reloaded tab may be handed back what it held; a probe's lease is also what allows their
second grade of it (the store refuses any other second grade).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

from mpctune.errors import ConflictError
from mpctune.store import Store, TrajectoryRecord, bench_runs, campaigns
from mpctune.store import labelling as queries

PROBE_EVERY = 10
#: Labels a cost model needs before one can be trained (below this the train/dev/test split
#: leaves splits too small to fit or to stop early on). The train job and the API use it.
MIN_LABELS = 10
#: How long a response handed out stays reserved for the session that got it [s].
LEASE_SECONDS = 600.0
# Lease races lost in a row before giving up (only concurrent sessions of one user lose one).
_LEASE_ATTEMPTS = 8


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
    ranking_due: bool = False
    """The pool is not ranked for the latest cost model yet (cold-start order was used):
    call :func:`~mpctune.labelling.ensure_ranking` off the request path."""


def _progress(mine: int, total: int) -> LabellingProgress:
    return LabellingProgress(mine, total, max(0, MIN_LABELS - total))


def progress(store: Store, *, user_id: int) -> LabellingProgress:
    """How many grades this user and everyone gave, and how many more are missing before a
    cost model can be trained (:data:`MIN_LABELS`)."""
    return _progress(*queries.label_counts(store, user_id=user_id))


def _probe_due(n_mine: int) -> bool:
    return n_mine >= PROBE_EVERY and n_mine % PROBE_EVERY == 0


def _choose(
    store: Store,
    user_id: int,
    region: int | None,
    exclude: Sequence[int],
    state: queries.QueueState,
    now: datetime,
    holder: str,
) -> tuple[TrajectoryRecord | None, bool]:
    if _probe_due(state.mine):
        probe = queries.probe_candidate(
            store, user_id=user_id, region=region, now=now, holder=holder
        )
        if probe is not None and probe.id not in exclude:
            return probe, True
    found = queries.first_unseen(
        store,
        user_id=user_id,
        region=region,
        ranking_id=state.ranking_id,
        exclude=exclude,
        now=now,
        holder=holder,
    )
    return found, False


def next_item(
    store: Store,
    *,
    user_id: int,
    region: int | None = None,
    exclude: Sequence[int] = (),
    session: str | None = None,
    now: datetime | None = None,
) -> NextItem | None:
    """The trajectory ``user_id`` should grade next (module docstring), leased to them, or
    None if nothing is left for them.

    Parameters
    ----------
    store : Store
    user_id : int
        The calibrator.
    region : int or None
        Restrict to one operating region (0..11).
    exclude : sequence of int
        Trajectory ids not to hand out now (already on the client's screen or prefetched).
    session : str or None
        The client session asking (one browser tab): what it holds a lease on may be handed
        to it again (after a reload), never to the user's other sessions. None: a client
        that is never handed again what it holds.
    now : datetime or None
        The time leases are judged at (UTC; default: now).

    Raises
    ------
    ConflictError
        Other sessions of this user took every candidate at the same instant, repeatedly.
    """
    now = now or datetime.now(UTC)
    holder = session or ""
    until = now + timedelta(seconds=LEASE_SECONDS)
    passed = list(exclude)
    with store.session():  # the choice and its lease: one transaction
        state = queries.queue_state(store, user_id=user_id)
        counts = _progress(state.mine, state.total)
        for _ in range(_LEASE_ATTEMPTS):
            found, probe = _choose(store, user_id, region, passed, state, now, holder)
            if found is None:
                return None
            leased = queries.claim_lease(
                store,
                user_id=user_id,
                trajectory_id=found.id,
                probe=probe,
                until=until,
                now=now,
                holder=holder,
            )
            if leased:
                return NextItem(found, probe, counts, ranking_due=state.ranking_due)
            passed.append(found.id)  # another session of this user got it first
    raise ConflictError("next item: your other sessions took every candidate; retry")


def next_pair(
    store: Store, *, user_id: int, region: int | None = None, exclude: Sequence[int] = ()
) -> tuple[TrajectoryRecord, TrajectoryRecord] | None:
    """Two trajectories of one region this user has not compared yet, or None.

    The first is taken in cold-start order among the user's non-skipped trajectories; the
    second is the least-graded other trajectory of its region not yet paired with it.
    Trajectories in ``exclude`` are on neither side (a client drawing the next pair ahead
    excludes the pair on screen).  A running campaign's compare items come first, each
    against the response it was proposed to beat (its region's champion).
    """
    pair = _campaign_pair(store, user_id=user_id, region=region, exclude=exclude)
    if pair is not None:
        return pair
    return queries.next_pair(store, user_id=user_id, region=region, exclude=exclude)


def _campaign_pair(
    store: Store, *, user_id: int, region: int | None, exclude: Sequence[int]
) -> tuple[TrajectoryRecord, TrajectoryRecord] | None:
    """The first pending campaign or bench-run comparison this user may answer, or None."""
    pending = bench_runs.pending_pairs(store) + campaigns.pending_pairs(store)
    if not pending:
        return None
    hidden = set(exclude) | store.labels.skipped(user_id=user_id)
    done = {frozenset((c.a_id, c.b_id)) for c in store.comparisons.list(user_id=user_id)}
    for item, against, item_region in pending:
        if region is not None and item_region != region:
            continue
        if {item, against} & hidden or frozenset((item, against)) in done:
            continue
        return store.trajectories.get(item), store.trajectories.get(against)
    return None
