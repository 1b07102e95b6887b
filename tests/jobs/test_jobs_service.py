"""submit_job / cancel_job against the store and DBOS, and the worker's failure path."""

from __future__ import annotations

import pytest

from mpctune.errors import ConflictError, InvalidInputError
from mpctune.jobs.engine import job_queue_client
from mpctune.jobs.service import cancel_job, submit_job
from mpctune.store import JobStatus, Store


def test_submit_records_and_enqueues_without_running(store: Store, system_url: str) -> None:
    job = submit_job(store, kind="tune", params={"regions": [2, 0]}, submitted_by=None)
    assert job.status is JobStatus.QUEUED
    assert job.params["regions"] == [0, 2]
    assert job.params["iterations"] == 50  # defaults filled in and stored
    assert job.workflow_id == f"mpctune-job-{job.id}"
    # No worker runs: the workflow waits on its queue.
    assert job_queue_client(system_url).status(job.workflow_id) == "ENQUEUED"
    assert store.jobs.get(job.id).status is JobStatus.QUEUED


def test_invalid_params_create_no_job(store: Store) -> None:
    with pytest.raises(InvalidInputError, match=r"params\.initial_points"):
        submit_job(store, kind="tune", params={"initial_points": 0}, submitted_by=None)
    assert store.jobs.list() == []


def test_cancel_a_queued_job(store: Store, system_url: str) -> None:
    job = submit_job(store, kind="generate", params={"n_closed_loop": 2}, submitted_by=None)
    cancelled = cancel_job(store, job_id=job.id)
    assert cancelled.status is JobStatus.CANCELLED
    assert cancelled.cancel_requested
    assert cancelled.finished_at is not None
    assert job.workflow_id is not None
    assert job_queue_client(system_url).status(job.workflow_id) == "CANCELLED"
    with pytest.raises(ConflictError, match="already cancelled"):
        cancel_job(store, job_id=job.id)


def test_seed_demo_creates_users_once_and_queues_a_generate_job(store: Store) -> None:
    from mpctune.jobs.demo import seed_demo

    lines = list(seed_demo(store))
    assert [u.role.value for u in store.users.list()] == ["admin", "engineer", "calibrator"]
    token = lines[0].rsplit(" ", 1)[-1]
    assert store.users.by_token(token) == store.users.list()[0]
    (job,) = store.jobs.list()
    assert (job.kind, job.status) == ("generate", JobStatus.QUEUED)
    again = list(seed_demo(store))
    assert len(store.users.list()) == 3 and len(store.jobs.list()) == 1
    assert "exist already" in again[0]
