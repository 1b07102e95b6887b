"""Bench runs: what a test bench uploaded for a refinement session's run requests.

A refinement session is a job (kind ``refine``, :mod:`mpctune.jobs.refine`) whose state —
its run requests, incumbents, per-region status — is one JSON document in ``app_values``
(``refine.<job id>``, written by the session's workflow alone).  An upload (REST, from the
bench) is the only other writer, and it writes here: the measured response as a trajectory
of source ``bench`` (key ``refine<session>:run<run>``, first in line for the Grade and
Compare pages) and a ``bench_runs`` row, in one transaction.  The same upload twice finds
the row; a different one for the same run is refused.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError

from mpctune.errors import ConflictError
from mpctune.store.campaigns import _put_first
from mpctune.store.models import BenchRun, Trajectory
from mpctune.store.records import JSONDict, TrajectoryIn
from mpctune.store.store import Store
from mpctune.store.trajectories import _encode_row


@dataclass(frozen=True)
class BenchRunRecord:
    """One stored bench result (see the module docstring)."""

    id: int
    session_id: int
    run_id: int
    trajectory_id: int
    sha256: str
    bench: str | None
    uploaded_by: int | None
    meta: JSONDict
    created_at: datetime


def state_key(session_id: int) -> str:
    """The ``app_values`` key of refinement session ``session_id``'s state."""
    return f"refine.{int(session_id)}"


def load_state(store: Store, session_id: int) -> JSONDict | None:
    """The session's state document, or None before its first write."""
    found = store.app_values.get(state_key(session_id))
    return None if found is None else dict(found.value)


def save_state(store: Store, session_id: int, state: JSONDict) -> None:
    """Replace the session's state document (the session's workflow only)."""
    store.app_values.put(state_key(session_id), state, user_id=None)


def trajectory_key(session_id: int, run_id: int) -> str:
    """The trajectory key of a run's bench response."""
    return f"refine{int(session_id)}:run{int(run_id)}"


def _record(row: BenchRun) -> BenchRunRecord:
    return BenchRunRecord(
        id=row.id,
        session_id=row.session_id,
        run_id=row.run_id,
        trajectory_id=row.trajectory_id,
        sha256=row.sha256,
        bench=row.bench,
        uploaded_by=row.uploaded_by,
        meta=dict(row.meta or {}),
        created_at=row.created_at,
    )


def _find(s: Any, session_id: int, run_id: int) -> BenchRun | None:
    found: BenchRun | None = s.scalar(
        select(BenchRun).where(BenchRun.session_id == session_id, BenchRun.run_id == run_id)
    )
    return found


def add_bench_run(
    store: Store,
    *,
    session_id: int,
    run_id: int,
    item: TrajectoryIn,
    sha256: str,
    bench: str | None,
    uploaded_by: int | None,
    meta: dict[str, Any],
    grade_first: bool = True,
) -> tuple[BenchRunRecord, bool]:
    """Store a run's bench result once; ``(record, created)``.

    The trajectory goes first in the Compare page's order and, with ``grade_first``, in
    the Grade page's ranking.

    Raises
    ------
    ConflictError
        The run already has a different result.
    InvalidInputError
        A malformed trajectory.
    """
    for attempt in range(2):
        try:
            with store.database.session() as s:
                existing = _find(s, session_id, run_id)
                if existing is not None:
                    if existing.sha256 != sha256:
                        raise ConflictError(
                            f"run {run_id} of session {session_id} already has a different "
                            f"result (uploaded {existing.created_at.isoformat()})"
                        )
                    return _record(existing), False
                lowest = s.scalar(select(func.min(Trajectory.region_seq)))
                row = _encode_row(item, (0 if lowest is None else int(lowest)) - 1)
                s.add(row)
                s.flush()
                bench_row = BenchRun(
                    session_id=session_id,
                    run_id=run_id,
                    trajectory_id=row.id,
                    sha256=sha256,
                    bench=bench,
                    uploaded_by=uploaded_by,
                    meta=meta,
                )
                s.add(bench_row)
                s.flush()
                if grade_first:
                    _put_first(s, [row.id])
                return _record(bench_row), True
        except ConflictError as exc:  # a concurrent upload of the same run won: read it back
            if attempt or not isinstance(exc.__cause__, IntegrityError):
                raise
    raise AssertionError("unreachable")


def bench_runs(store: Store, session_id: int) -> list[BenchRunRecord]:
    """The session's stored bench results, by run."""
    with store.database.session(write=False) as s:
        rows = s.scalars(
            select(BenchRun).where(BenchRun.session_id == session_id).order_by(BenchRun.run_id)
        )
        return [_record(r) for r in rows]


def measured_trace(store: Store, trajectory_id: int) -> list[list[float]] | None:
    """The bench log behind a bench trajectory as uploaded (resampled to the trajectory's
    grid, not denoised, normalised like its ``y_norm``): ``[boost, egr]``, or None (not a
    bench run, or stored before the log was kept)."""
    with store.database.session(write=False) as s:
        meta = s.scalar(select(BenchRun.meta).where(BenchRun.trajectory_id == trajectory_id))
    trace = (meta or {}).get("y_measured_norm")
    return [list(map(float, trace[0])), list(map(float, trace[1]))] if trace else None


def pending_pairs(store: Store) -> list[tuple[int, int, int]]:
    """``(run's response, incumbent's response, region)`` of every running session's
    uploaded candidate runs not compared yet: pairs the Compare page offers first."""
    from mpctune.store.campaigns import answer_counts
    from mpctune.store.records import JobStatus

    out: list[tuple[int, int, int]] = []
    for job in store.jobs.list(kind="refine", status=JobStatus.RUNNING):
        state = load_state(store, job.id) or {}
        uploads = {u.run_id: u.trajectory_id for u in bench_runs(store, job.id)}
        wanted = [
            (uploads[int(r["id"])], uploads[int(r["against"])], int(r["region"]))
            for r in state.get("runs") or []
            if r.get("against") is not None
            and int(r["id"]) in uploads
            and int(r["against"]) in uploads
        ]
        if not wanted:
            continue
        answers = answer_counts(store, [a for a, _, _ in wanted])
        out.extend(w for w in wanted if answers.compared(w[0]) == 0)
    return out
