"""Jobs: submit (engineer), list and get (everyone), cancel (engineer); the workers running
them (engineer).

Submission and cancellation go through :mod:`mpctune.jobs.service` (the same functions the
CLI uses); this process only records and enqueues, workers run the jobs.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Annotated, Any

from fastapi import APIRouter, Query

from mpctune.api import schemas, serializers
from mpctune.api.deps import AnyUser, Engineer, PathId, SettingsDep, StoreDep
from mpctune.api.routers import ERROR_RESPONSES
from mpctune.jobs.params import params_schemas
from mpctune.store import JobStatus, Role

router = APIRouter(responses=ERROR_RESPONSES, tags=["jobs"])


@router.post(
    "/jobs",
    status_code=202,
    response_model=schemas.Job,
    responses={
        409: {
            "model": schemas.ErrorBody,
            "description": "client_key used for another job, or a precondition fails "
            "(tune without a cost model, train with too few labels)",
        },
        422: {
            "model": schemas.ErrorBody,
            "description": "Invalid params: a field out of range, a referenced object "
            "missing, or a job larger than the per-job limit",
        },
        429: {
            "model": schemas.ErrorBody,
            "description": "Quota of queued and running jobs reached (per user or overall)",
        },
    },
)
def submit(
    body: schemas.JobIn, store: StoreDep, settings: SettingsDep, user: Engineer
) -> schemas.Job:
    """Queue a generate / train / tune / validate job (params per docs/api.md).

    With ``client_key``, a retry returns the job the first request queued (202 again).
    """
    from mpctune.jobs.service import submit_job

    record = submit_job(
        store,
        kind=body.kind,
        params=body.params,
        submitted_by=user.id,
        system_url=settings.dbos_system_database_url,
        client_key=body.client_key,
    )
    return serializers.job_detail(record)


@router.get("/job-kinds", response_model=dict[str, dict[str, Any]])
def job_kinds(_: AnyUser) -> dict[str, dict[str, Any]]:
    """The JSON schema of each job kind's ``params``, by kind: defaults, bounds, a ``title``
    per field (the browser's job form labels) and ``x-widget`` where a field's control lists
    stored objects or plants.  Deprecated names are listed under ``x-deprecated-names``."""
    return params_schemas()


@router.get("/jobs", response_model=list[schemas.Job])
def list_jobs(
    store: StoreDep,
    _: AnyUser,
    status: Annotated[schemas.JobStatusName | None, Query()] = None,
    kind: Annotated[schemas.JobKindName | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 200,
) -> list[schemas.Job]:
    """Jobs, newest first."""
    records = store.jobs.list(
        status=None if status is None else JobStatus(status), kind=kind, limit=limit
    )
    return [serializers.job_detail(r) for r in records]


@router.get("/jobs/{job_id}", response_model=schemas.Job)
def get_job(job_id: PathId, store: StoreDep, _: AnyUser) -> schemas.Job:
    """One job: status, progress, message, error and result links."""
    return serializers.job_detail(store.jobs.get(job_id))


@router.post("/jobs/{job_id}/cancel", status_code=202, response_model=schemas.Job)
def cancel(job_id: PathId, store: StoreDep, settings: SettingsDep, user: Engineer) -> schemas.Job:
    """Cancel a queued or running job and its children (409 if it has finished).

    Engineers cancel their own jobs (403 for another's); admins cancel any. The author is
    recorded (``cancelled_by``, audit trail).
    """
    from mpctune.jobs.service import cancel_job

    record = cancel_job(
        store,
        job_id=job_id,
        system_url=settings.dbos_system_database_url,
        by=user.id,
        own_only=user.role is not Role.ADMIN,
    )
    return serializers.job_detail(record)


@router.get("/workers", response_model=list[schemas.WorkerOut])
def list_workers(store: StoreDep, settings: SettingsDep, _: Engineer) -> list[schemas.WorkerOut]:
    """The job workers that share this database, most recently seen first.

    A worker is alive while its heartbeat is younger than ``MPCTUNE_WORKER_STALE_S``; with
    none alive, queued jobs wait.
    """
    from mpctune.store.workers import is_alive

    return [
        schemas.WorkerOut(**asdict(w), alive=is_alive(w, stale_s=settings.worker_stale_s))
        for w in store.workers.list()
    ]
