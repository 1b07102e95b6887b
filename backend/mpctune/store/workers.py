"""Job workers' heartbeats, and the claim that lets one live worker take over a dead one.

Every worker writes its row every few seconds (:meth:`WorkerRepository.beat`). A row whose
``last_seen`` is older than the stale time belongs to a worker that died (kill -9, lost
machine) or stopped; :meth:`WorkerRepository.claim_stale` lets exactly one live worker
claim it — a conditional UPDATE, so two claimants cannot both win — before it recovers the
dead worker's pending workflows and removes the row (:meth:`WorkerRepository.remove`). A
claimant that dies before removing the row leaves it stale again, to be claimed anew.
"""

from __future__ import annotations

import builtins
from datetime import datetime, timedelta

from sqlalchemy import select, update

from mpctune.store.database import Database, insert_once
from mpctune.store.models import Worker, utcnow
from mpctune.store.records import WorkerRecord


def _record(row: Worker) -> WorkerRecord:
    return WorkerRecord(
        executor_id=row.executor_id,
        hostname=row.hostname,
        pid=row.pid,
        started_at=row.started_at,
        last_seen=row.last_seen,
        claimed_by=row.claimed_by,
        ready_at=row.ready_at,
    )


class WorkerRepository:
    """The ``workers`` table: one row per executor id."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def beat(self, executor_id: str, *, hostname: str, pid: int) -> None:
        """Record that ``executor_id`` is alive now (inserting its row the first time).

        A worker restarted under the same id takes its row back, claim or not.
        """
        now = utcnow()
        with self._db.session() as s:
            row, created = insert_once(
                s,
                lambda: s.get(Worker, executor_id),
                lambda: Worker(
                    executor_id=executor_id,
                    hostname=hostname,
                    pid=pid,
                    started_at=now,
                    last_seen=now,
                ),
            )
            if not created:
                if row.pid != pid or row.hostname != hostname:
                    row.started_at = now
                    row.ready_at = None  # a new process warms up again
                row.hostname, row.pid, row.last_seen, row.claimed_by = hostname, pid, now, None

    def mark_ready(self, executor_id: str, *, hostname: str, pid: int) -> None:
        """Record that ``executor_id`` has warmed up and takes jobs now (row made if none)."""
        self.beat(executor_id, hostname=hostname, pid=pid)
        with self._db.session() as s:
            row = s.get(Worker, executor_id)
            if row is not None:
                row.ready_at = utcnow()

    def list(self) -> list[WorkerRecord]:
        """Every known worker, most recently seen first."""
        with self._db.session(write=False) as s:
            rows = s.scalars(select(Worker).order_by(Worker.last_seen.desc(), Worker.executor_id))
            return [_record(r) for r in rows]

    def claim_stale(self, claimant: str, *, stale_s: float) -> builtins.list[str]:
        """Claim the workers silent for more than ``stale_s`` seconds; returns their ids.

        Each returned row now carries ``claimed_by = claimant`` and a fresh ``last_seen``,
        so no other worker claims it within the next ``stale_s``.
        """
        now = utcnow()
        cutoff = now - timedelta(seconds=stale_s)
        with self._db.session(write=False) as s:
            candidates = list(
                s.scalars(
                    select(Worker.executor_id).where(
                        Worker.last_seen < cutoff, Worker.executor_id != claimant
                    )
                )
            )
        claimed = []
        for executor_id in candidates:
            with self._db.session() as s:
                won = s.execute(
                    update(Worker)
                    .where(Worker.executor_id == executor_id, Worker.last_seen < cutoff)
                    .values(claimed_by=claimant, last_seen=now)
                    .execution_options(synchronize_session=False)
                )
                if won.rowcount == 1:  # type: ignore[attr-defined]
                    claimed.append(executor_id)
        return claimed

    def remove(self, executor_id: str, *, claimed_by: str | None = None) -> bool:
        """Delete a worker's row (only if still claimed by ``claimed_by``, when given)."""
        with self._db.session() as s:
            row = s.get(Worker, executor_id)
            if row is None or (claimed_by is not None and row.claimed_by != claimed_by):
                return False
            s.delete(row)
            return True


def is_alive(worker: WorkerRecord, *, stale_s: float, now: datetime | None = None) -> bool:
    """Whether ``worker`` has been heard of within the last ``stale_s`` seconds."""
    return ((now or utcnow()) - worker.last_seen).total_seconds() <= stale_s
