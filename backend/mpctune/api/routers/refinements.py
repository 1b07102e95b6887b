"""Refinement sessions on a test bench: open and cancel (engineer), watch (everyone), the
bench's run requests and result uploads (engineer: the bench's own token).

A session is a job of kind ``refine`` (:mod:`mpctune.jobs.refine`); the protocol a bench's
software follows is docs/bench-protocol.md.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from mpctune.api import schemas, serializers
from mpctune.api.deps import AnyUser, Engineer, PathId, SettingsDep, StoreDep
from mpctune.api.errors import ApiError
from mpctune.api.routers import ERROR_RESPONSES
from mpctune.errors import NotFoundError
from mpctune.store import JobRecord, Role, Store

router = APIRouter(responses=ERROR_RESPONSES, tags=["refinements"])

_UPLOAD_BODY: dict[str, Any] = {
    "required": True,
    "content": {
        "application/json": {
            "schema": {
                "type": "object",
                "required": ["sample_time_s", "signals", "units"],
                "properties": {
                    "sample_time_s": {"type": "number"},
                    "t0_s": {"type": "number"},
                    "signals": {"type": "object"},
                    "units": {"type": "object"},
                    "noise_std": {"type": "object"},
                    "bench": {"type": "string"},
                },
            }
        },
        "text/csv": {"schema": {"type": "string"}},
        "application/x-matlab-data": {"schema": {"type": "string", "format": "binary"}},
    },
}


def _job(store: Store, job_id: int) -> JobRecord:
    from mpctune.jobs.refine import refine_job

    try:
        return refine_job(store, job_id)
    except NotFoundError as exc:
        raise ApiError(404, str(exc)) from None


def _out(store: Store, job: JobRecord) -> schemas.Refinement:
    from mpctune.jobs.refine import refine_status

    status = refine_status(store, job)
    out = serializers.job_detail(job)
    return schemas.Refinement.model_validate({**status, "job": out})


@router.post(
    "/refinements",
    status_code=202,
    response_model=schemas.Refinement,
    responses={429: {"model": schemas.ErrorBody, "description": "Quota of open jobs reached"}},
)
def open_session(
    body: schemas.RefinementIn, store: StoreDep, settings: SettingsDep, user: Engineer
) -> schemas.Refinement:
    """Open a session on a controller set; with ``client_key`` a retry returns the same one."""
    from mpctune.jobs.refine import submit_refinement

    job = submit_refinement(
        store,
        params=body.params,
        submitted_by=user.id,
        system_url=settings.dbos_system_database_url,
        client_key=body.client_key,
    )
    return _out(store, job)


@router.get("/refinements", response_model=list[schemas.Refinement])
def list_sessions(
    store: StoreDep, _: AnyUser, limit: Annotated[int, Query(ge=1, le=200)] = 20
) -> list[schemas.Refinement]:
    """Refinement sessions, newest first."""
    from mpctune.jobs.refine import KIND

    return [_out(store, j) for j in store.jobs.list(kind=KIND, limit=limit)]


@router.get("/refinements/{job_id}", response_model=schemas.Refinement)
def get_session(job_id: PathId, store: StoreDep, _: AnyUser) -> schemas.Refinement:
    """One session: phase, runs by status, per-region incumbent, the result once finished."""
    return _out(store, _job(store, job_id))


@router.get("/refinements/{job_id}/runs", response_model=list[schemas.RunRequest])
def list_runs(
    job_id: PathId,
    store: StoreDep,
    _: AnyUser,
    status: Annotated[
        str | None, Query(pattern="^(requested|uploaded|answered|withdrawn)$")
    ] = None,
) -> list[schemas.RunRequest]:
    """The session's run requests (``status=requested``: what the bench should run now)."""
    from mpctune.jobs.refine import session_runs

    _job(store, job_id)
    return [schemas.RunRequest.model_validate(r) for r in session_runs(store, job_id, status)]


@router.get("/refinements/{job_id}/runs/{run_id}", response_model=schemas.RunRequest)
def get_run(job_id: PathId, run_id: PathId, store: StoreDep, _: AnyUser) -> schemas.RunRequest:
    """One run request with its status."""
    from mpctune.jobs.refine import session_runs

    _job(store, job_id)
    found = next((r for r in session_runs(store, job_id) if r["id"] == run_id), None)
    if found is None:
        raise ApiError(404, f"run {run_id} is not in refinement session {job_id}")
    return schemas.RunRequest.model_validate(found)


@router.post(
    "/refinements/{job_id}/runs/{run_id}/result",
    status_code=201,
    response_model=schemas.BenchResult,
    openapi_extra={"requestBody": _UPLOAD_BODY},
    responses={200: {"model": schemas.BenchResult, "description": "The same result again"}},
)
async def upload_result(
    job_id: PathId,
    run_id: PathId,
    request: Request,
    response: Response,
    store: StoreDep,
    user: Engineer,
) -> schemas.BenchResult:
    """Upload the bench's measured result of a run (JSON, CSV or ``.mat``; see
    docs/bench-protocol.md): 201 stored, 200 the same result was stored before."""
    from mpctune.features import EXTENDED
    from mpctune.jobs.refine import receive_result

    body = await request.body()
    content_type = request.headers.get("content-type", "")

    def receive() -> tuple[Any, bool]:
        _job(store, job_id)
        record, created, _ = receive_result(
            store,
            job_id=job_id,
            run_id=run_id,
            content_type=content_type,
            body=body,
            uploaded_by=user.id,
        )
        return record, created

    record, created = await run_in_threadpool(receive)
    if not created:
        response.status_code = 200
    trajectory = await run_in_threadpool(store.trajectories.get, record.trajectory_id)
    features = dict(zip(EXTENDED.names, (float(v) for v in trajectory.features), strict=False))
    return schemas.BenchResult(
        run_id=record.run_id,
        session_id=record.session_id,
        trajectory_id=record.trajectory_id,
        bench=record.bench,
        created=created,
        features=features,
    )


@router.post("/refinements/{job_id}/cancel", status_code=202, response_model=schemas.Refinement)
def cancel(
    job_id: PathId, store: StoreDep, settings: SettingsDep, user: Engineer
) -> schemas.Refinement:
    """Cancel a session (its open runs are withdrawn with it); 409 once it has finished."""
    from mpctune.jobs.service import cancel_job

    _job(store, job_id)
    job = cancel_job(
        store,
        job_id=job_id,
        system_url=settings.dbos_system_database_url,
        by=user.id,
        own_only=user.role is not Role.ADMIN,
    )
    return _out(store, job)
