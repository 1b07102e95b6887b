"""submit_job / cancel_job against the store and DBOS, and the worker's failure path."""

from __future__ import annotations

import pytest

from mpctune.errors import ConflictError, InvalidInputError
from mpctune.jobs.engine import job_queue_client
from mpctune.jobs.service import cancel_job, submit_job
from mpctune.store import JobStatus, Store


def test_submit_records_and_enqueues_without_running(
    store: Store, system_url: str, cost_model_id: int
) -> None:
    job = submit_job(store, kind="tune", params={"regions": [2, 0]}, submitted_by=None)
    assert job.status is JobStatus.QUEUED
    assert job.params["regions"] == [0, 2]
    assert job.params["iterations"] == 50  # defaults filled in and stored
    assert job.workflow_id == f"mpctune-job-{job.id}"
    # No worker runs: the workflow waits on its queue.
    assert job_queue_client(system_url).status(job.workflow_id) == "ENQUEUED"
    assert store.jobs.get(job.id).status is JobStatus.QUEUED


def test_invalid_params_create_no_job(store: Store) -> None:
    with pytest.raises(InvalidInputError, match=r"params\.n_initial"):
        submit_job(store, kind="tune", params={"n_initial": 0}, submitted_by=None)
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


def test_the_same_client_key_returns_the_same_job(store: Store, system_url: str) -> None:
    user, _ = store.users.create("eve", "engineer")
    first = submit_job(
        store, kind="generate", params={"n_closed_loop": 2}, submitted_by=user.id, client_key="k1"
    )
    again = submit_job(
        store, kind="generate", params={"n_closed_loop": 2}, submitted_by=user.id, client_key="k1"
    )
    assert again.id == first.id and again.workflow_id == first.workflow_id
    assert len(store.jobs.list()) == 1
    with pytest.raises(ConflictError, match="client_key"):
        submit_job(
            store, kind="generate", params={"n_closed_loop": 3}, submitted_by=user.id,
            client_key="k1",
        )  # fmt: skip
    other, _ = store.users.create("mallory", "engineer")  # keys are per submitter
    theirs = submit_job(
        store, kind="generate", params={"n_closed_loop": 2}, submitted_by=other.id, client_key="k1"
    )
    assert theirs.id != first.id


def test_a_failed_enqueue_leaves_the_job_queued_for_the_workers(
    store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mpctune.jobs import service
    from mpctune.jobs.engine import JobEngineError

    class Down:
        def enqueue_job(self, job_id: int, kind: str) -> str:
            raise JobEngineError("system database unreachable")

    monkeypatch.setattr(service, "job_queue_client", lambda url: Down())
    job = submit_job(store, kind="generate", params={"n_closed_loop": 2}, submitted_by=None)
    # Recorded and queued, not failed: the workers' reconciliation enqueues it.
    assert job.status is JobStatus.QUEUED and job.workflow_id is None
    assert store.jobs.get(job.id).status is JobStatus.QUEUED


def test_engineers_cancel_only_their_own_jobs_and_the_author_is_recorded(
    store: Store, system_url: str
) -> None:
    from mpctune.errors import PermissionDeniedError

    eve, _ = store.users.create("eve", "engineer")
    bob, _ = store.users.create("bob", "engineer")
    admin, _ = store.users.create("root", "admin")
    job = submit_job(store, kind="generate", params={"n_closed_loop": 2}, submitted_by=eve.id)
    with pytest.raises(PermissionDeniedError, match="another user"):
        cancel_job(store, job_id=job.id, by=bob.id, own_only=True)
    assert store.jobs.get(job.id).status is JobStatus.QUEUED  # untouched
    done = cancel_job(store, job_id=job.id, by=admin.id, own_only=False)
    assert done.status is JobStatus.CANCELLED and done.cancelled_by == admin.id
    (event,) = store.audit.list(object_kind="job", object_id=job.id)
    assert (event.action, event.actor_id) == ("cancel", admin.id)
