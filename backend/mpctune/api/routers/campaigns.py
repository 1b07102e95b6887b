"""Feedback campaigns: start (engineer), watch (everyone), cancel (engineer).

A campaign is a job of kind ``campaign`` (:mod:`mpctune.jobs.campaign`); these routes add
what the job row alone does not say: the round, the answers still wanted, per-region status.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from mpctune.api import schemas, serializers
from mpctune.api.deps import AnyUser, Engineer, PathId, SettingsDep, StoreDep
from mpctune.api.errors import ApiError
from mpctune.api.routers import ERROR_RESPONSES
from mpctune.store import JobRecord, Role, Store

router = APIRouter(responses=ERROR_RESPONSES, tags=["campaigns"])


def _campaign_job(store: Store, job_id: int) -> JobRecord:
    from mpctune.jobs.campaign import KIND

    job = store.jobs.get(job_id)
    if job.kind != KIND:
        raise ApiError(404, f"job {job_id} is not a campaign")
    return job


def _out(store: Store, job: JobRecord) -> schemas.Campaign:
    from mpctune.jobs.campaign import campaign_status

    status = campaign_status(store, job)
    out = serializers.job_detail(job)
    return schemas.Campaign.model_validate({**status, "job": out})


@router.post(
    "/campaigns",
    status_code=202,
    response_model=schemas.Campaign,
    responses={
        409: {"model": schemas.ErrorBody, "description": "Too few labels to train on"},
        429: {"model": schemas.ErrorBody, "description": "Quota of open jobs reached"},
    },
)
def start(
    body: schemas.CampaignIn, store: StoreDep, settings: SettingsDep, user: Engineer
) -> schemas.Campaign:
    """Queue a campaign; with ``client_key`` a retry returns the same one (202 again)."""
    from mpctune.jobs.campaign import submit_campaign

    job = submit_campaign(
        store,
        params=body.params,
        submitted_by=user.id,
        system_url=settings.dbos_system_database_url,
        client_key=body.client_key,
    )
    return _out(store, job)


@router.get("/campaigns", response_model=list[schemas.Campaign])
def list_campaigns(
    store: StoreDep, _: AnyUser, limit: Annotated[int, Query(ge=1, le=200)] = 20
) -> list[schemas.Campaign]:
    """Campaigns, newest first."""
    from mpctune.jobs.campaign import KIND

    return [_out(store, j) for j in store.jobs.list(kind=KIND, limit=limit)]


@router.get("/campaigns/{job_id}", response_model=schemas.Campaign)
def get_campaign(job_id: PathId, store: StoreDep, _: AnyUser) -> schemas.Campaign:
    """One campaign: round, answers wanted and received, per-region status and confidence."""
    return _out(store, _campaign_job(store, job_id))


@router.post("/campaigns/{job_id}/cancel", status_code=202, response_model=schemas.Campaign)
def cancel(
    job_id: PathId, store: StoreDep, settings: SettingsDep, user: Engineer
) -> schemas.Campaign:
    """Cancel a campaign (its running child job stops with it); 409 once it has finished."""
    from mpctune.jobs.service import cancel_job

    _campaign_job(store, job_id)
    job = cancel_job(
        store,
        job_id=job_id,
        system_url=settings.dbos_system_database_url,
        by=user.id,
        own_only=user.role is not Role.ADMIN,
    )
    return _out(store, job)
