"""Job rows (state machine enforced here) and per-(region, restart) tuning results."""

from __future__ import annotations

import math
from typing import Any

from sqlalchemy import func, select

from mpctune.errors import ConflictError, InvalidInputError, NotFoundError, PermissionDeniedError
from mpctune.store.audit import add_event
from mpctune.store.database import Database, insert_once
from mpctune.store.models import Job, RegionResult, utcnow
from mpctune.store.records import (
    ALLOWED_TRANSITIONS,
    JobRecord,
    JobStatus,
    JSONDict,
    RegionResultRecord,
)

JOB_KINDS = ("generate", "train", "tune", "validate", "campaign", "refine")


def _job_record(row: Job) -> JobRecord:
    return JobRecord(
        id=row.id,
        kind=row.kind,
        params=row.params,
        status=JobStatus(row.status),
        progress=row.progress,
        message=row.message,
        error=row.error,
        result=row.result,
        workflow_id=row.workflow_id,
        cancel_requested=row.cancel_requested,
        submitted_by=row.submitted_by,
        created_at=row.created_at,
        started_at=row.started_at,
        finished_at=row.finished_at,
        client_key=row.client_key,
        cancelled_by=row.cancelled_by,
    )


def _apply_status(row: Job, status: JobStatus) -> None:
    current = JobStatus(row.status)
    if status == current:
        return
    if status not in ALLOWED_TRANSITIONS[current]:
        raise ConflictError(f"job {row.id}: cannot go from {current.value} to {status.value}")
    row.status = status.value
    if status == JobStatus.RUNNING and row.started_at is None:
        row.started_at = utcnow()
    if status.is_terminal:
        row.finished_at = utcnow()
        if status == JobStatus.SUCCEEDED:
            row.progress = 1.0


class JobRepository:
    """Jobs: queued → running → succeeded | failed | cancelled."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def create(self, kind: str, params: JSONDict, submitted_by: int | None) -> JobRecord:
        """A new queued job (params already validated by the job service)."""
        record, _ = self.create_once(kind, params, submitted_by, client_key=None)
        return record

    def create_once(
        self, kind: str, params: JSONDict, submitted_by: int | None, *, client_key: str | None
    ) -> tuple[JobRecord, bool]:
        """A new queued job, or the one this submitter already created under ``client_key``.

        Returns the job and whether it is new. Without a key every call creates a job.

        Raises
        ------
        ConflictError
            The key was used before by this submitter for another kind or other params.
        """
        if kind not in JOB_KINDS:
            raise InvalidInputError(f"kind: must be one of {list(JOB_KINDS)}, got {kind!r}")
        with self._db.session() as s:

            def find() -> Job | None:
                if client_key is None:
                    return None
                owner = (
                    Job.submitted_by.is_(None)
                    if submitted_by is None
                    else Job.submitted_by == submitted_by
                )
                return s.scalar(select(Job).where(owner, Job.client_key == client_key))

            def make() -> Job:
                return Job(
                    kind=kind,
                    params=dict(params),
                    status=JobStatus.QUEUED.value,
                    progress=0.0,
                    message="queued",
                    submitted_by=submitted_by,
                    client_key=client_key,
                )

            row, created = insert_once(s, find, make)
            s.flush()
            if not created and (row.kind, row.params) != (kind, dict(params)):
                raise ConflictError(f"client_key {client_key!r} was used for another job")
            return _job_record(row), created

    def by_client_key(self, submitted_by: int | None, client_key: str) -> JobRecord | None:
        """The job this submitter created under ``client_key``, or None."""
        owner = (
            Job.submitted_by.is_(None) if submitted_by is None else Job.submitted_by == submitted_by
        )
        with self._db.session(write=False) as s:
            row = s.scalar(select(Job).where(owner, Job.client_key == client_key))
            return None if row is None else _job_record(row)

    def count_open(self, *, submitted_by: int | None = None) -> int:
        """Queued and running jobs (of ``submitted_by`` if given)."""
        query = select(func.count(Job.id)).where(
            Job.status.in_([JobStatus.QUEUED.value, JobStatus.RUNNING.value])
        )
        if submitted_by is not None:
            query = query.where(Job.submitted_by == submitted_by)
        with self._db.session(write=False) as s:
            return int(s.scalar(query) or 0)

    def get(self, job_id: int) -> JobRecord:
        """One job (NotFoundError otherwise)."""
        with self._db.session(write=False) as s:
            row = s.get(Job, job_id)
            if row is None:
                raise NotFoundError(f"job {job_id} not found")
            return _job_record(row)

    def list(
        self,
        *,
        status: JobStatus | str | None = None,
        kind: str | None = None,
        limit: int = 200,
    ) -> list[JobRecord]:
        """Jobs, newest first, optionally filtered."""
        query = select(Job).order_by(Job.id.desc()).limit(limit)
        if status is not None:
            query = query.where(Job.status == JobStatus(status).value)
        if kind is not None:
            query = query.where(Job.kind == kind)
        with self._db.session(write=False) as s:
            return [_job_record(r) for r in s.scalars(query)]

    def update(
        self,
        job_id: int,
        *,
        status: JobStatus | str | None = None,
        progress: float | None = None,
        message: str | None = None,
        error: str | None = None,
        result: JSONDict | None = None,
        workflow_id: str | None = None,
    ) -> JobRecord:
        """Change the given fields; None leaves a field as it is.

        Status changes follow :data:`~mpctune.store.records.ALLOWED_TRANSITIONS`
        (setting the current status again is a no-op); entering running stamps
        ``started_at``, a terminal state ``finished_at``.

        Raises
        ------
        ConflictError
            A transition out of a terminal state or otherwise not allowed.
        InvalidInputError
            Progress outside [0, 1].
        """
        if progress is not None and not (math.isfinite(progress) and 0.0 <= progress <= 1.0):
            raise InvalidInputError(f"progress: must be in [0, 1], got {progress}")
        with self._db.session() as s:
            row = s.get(Job, job_id, with_for_update=True)
            if row is None:
                raise NotFoundError(f"job {job_id} not found")
            if status is not None:
                _apply_status(row, JobStatus(status))
            changes: dict[str, Any] = {
                "progress": progress,
                "message": message,
                "error": error,
                "result": result,
                "workflow_id": workflow_id,
            }
            for name, value in changes.items():
                if value is not None:
                    setattr(row, name, value)
            s.flush()
            return _job_record(row)

    def request_cancel(
        self, job_id: int, *, by: int | None = None, own_only: bool = False
    ) -> JobRecord:
        """Flag the job for cancellation by user ``by`` (its status is left to the engine).

        Workers check ``cancel_requested`` and move the job to cancelled. The first request
        records its author (``cancelled_by`` and an audit event); a repeated one is a no-op.

        Parameters
        ----------
        job_id : int
            The job.
        by : int or None
            The user asking (None: the system).
        own_only : bool
            Refuse unless ``by`` submitted the job (engineers; admins cancel any job).

        Raises
        ------
        ConflictError
            The job has already finished.
        PermissionDeniedError
            ``own_only`` and the job is another user's.
        """
        with self._db.session() as s:
            row = s.get(Job, job_id, with_for_update=True)
            if row is None:
                raise NotFoundError(f"job {job_id} not found")
            if own_only and row.submitted_by != by:
                raise PermissionDeniedError(f"job {job_id} was submitted by another user")
            if JobStatus(row.status).is_terminal:
                raise ConflictError(f"job {job_id} already {row.status}")
            if not row.cancel_requested:
                row.cancel_requested = True
                row.cancelled_by = by
                add_event(
                    s,
                    actor_id=by,
                    action="cancel",
                    object_kind="job",
                    object_id=job_id,
                    detail={"kind": row.kind, "status": row.status},
                )
            s.flush()
            return _job_record(row)


def _result_record(row: RegionResult) -> RegionResultRecord:
    return RegionResultRecord(
        id=row.id,
        job_id=row.job_id,
        region=row.region,
        restart=row.restart,
        payload=row.payload,
        created_at=row.created_at,
    )


class RegionResultRepository:
    """One row per (job, region, restart): a re-run step cannot duplicate a result."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def put(self, job_id: int, region: int, restart: int, payload: JSONDict) -> RegionResultRecord:
        """Store the result once; a second put with the same key returns the first one."""
        with self._db.session() as s:

            def find() -> RegionResult | None:
                return s.scalar(
                    select(RegionResult).where(
                        RegionResult.job_id == job_id,
                        RegionResult.region == region,
                        RegionResult.restart == restart,
                    )
                )

            def make() -> RegionResult:
                if s.get(Job, job_id) is None:
                    raise NotFoundError(f"job {job_id} not found")
                return RegionResult(job_id=job_id, region=region, restart=restart, payload=payload)

            existing, _ = insert_once(s, find, make)
            return _result_record(existing)

    def list(self, job_id: int) -> list[RegionResultRecord]:
        """A job's results by (region, restart)."""
        query = (
            select(RegionResult)
            .where(RegionResult.job_id == job_id)
            .order_by(RegionResult.region, RegionResult.restart)
        )
        with self._db.session(write=False) as s:
            return [_result_record(r) for r in s.scalars(query)]
