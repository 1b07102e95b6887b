"""Reconciliation of job rows with their workflows, and the transient-error retry it relies on.

The engine is a fake recording what it was asked (the fault suite runs the real one); the
store is real, on both databases.
"""

from __future__ import annotations

from datetime import timedelta
from typing import Any

import pytest
from sqlalchemy import update
from sqlalchemy.exc import OperationalError

from mpctune.errors import NotFoundError
from mpctune.jobs.engine import WorkflowState, workflow_id_for
from mpctune.jobs.reconcile import reconcile_jobs
from mpctune.jobs.workflows import describe_error
from mpctune.store import JobStatus, Store
from mpctune.store.database import TransientStoreError, is_transient, retry_transient
from mpctune.store.models import Job, utcnow


class FakeEngine:
    def __init__(self, states: dict[str, WorkflowState] | None = None) -> None:
        self.states = dict(states or {})
        self.enqueued: list[int] = []

    def workflow(self, workflow_id: str) -> WorkflowState | None:
        return self.states.get(workflow_id)

    def enqueue_job(self, job_id: int, kind: str) -> str:
        self.enqueued.append(job_id)
        workflow_id = workflow_id_for(job_id)
        self.states[workflow_id] = WorkflowState("ENQUEUED", None, None, None)
        return workflow_id


def _age(store: Store, job_id: int, seconds: float) -> None:
    with store.session() as s:
        s.execute(
            update(Job)
            .where(Job.id == job_id)
            .values(created_at=utcnow() - timedelta(seconds=seconds))
        )


def _state(status: str, *, output: Any = None, error: str | None = None) -> WorkflowState:
    return WorkflowState(status=status, executor_id="w0", output=output, error=error)


def test_a_job_left_without_workflow_is_enqueued_once_past_the_grace(store: Store) -> None:
    young = store.jobs.create("generate", {"n_closed_loop": 2}, None)
    old = store.jobs.create("generate", {"n_closed_loop": 2}, None)
    _age(store, old.id, 60)
    engine = FakeEngine()
    done = reconcile_jobs(store, engine, grace_s=10)
    assert done.enqueued == [old.id] and engine.enqueued == [old.id]
    assert store.jobs.get(old.id).workflow_id == workflow_id_for(old.id)
    assert store.jobs.get(young.id).workflow_id is None  # maybe still being submitted
    again = reconcile_jobs(store, engine, grace_s=10)
    assert again.enqueued == [] and engine.enqueued == [old.id]  # enqueued once


def test_ended_workflows_give_their_jobs_a_final_state(store: Store) -> None:
    errored = store.jobs.create("train", {}, None)
    store.jobs.update(errored.id, status=JobStatus.RUNNING)
    stuck_queued = store.jobs.create("train", {}, None)
    succeeded = store.jobs.create("train", {}, None)
    store.jobs.update(succeeded.id, status=JobStatus.RUNNING)
    cancelled = store.jobs.create("train", {}, None)
    store.jobs.request_cancel(cancelled.id)
    pending = store.jobs.create("train", {}, None)
    engine = FakeEngine(
        {
            workflow_id_for(errored.id): _state("ERROR", error="TransientStoreError: gone"),
            workflow_id_for(stuck_queued.id): _state("MAX_RECOVERY_ATTEMPTS_EXCEEDED"),
            workflow_id_for(succeeded.id): _state("SUCCESS", output={"cost_model_id": 4}),
            workflow_id_for(cancelled.id): _state("CANCELLED"),
            workflow_id_for(pending.id): _state("PENDING"),
        }
    )
    done = reconcile_jobs(store, engine)
    assert sorted(done.finished) == sorted(
        [errored.id, stuck_queued.id, succeeded.id, cancelled.id]
    )
    failed = store.jobs.get(errored.id)
    assert failed.status is JobStatus.FAILED and failed.error is not None
    assert "TransientStoreError: gone" in failed.error  # the reason, readable
    never = store.jobs.get(stuck_queued.id)
    assert never.status is JobStatus.FAILED and "MAX_RECOVERY_ATTEMPTS_EXCEEDED" in (
        never.error or ""
    )
    ok = store.jobs.get(succeeded.id)
    assert ok.status is JobStatus.SUCCEEDED and ok.result == {"cost_model_id": 4}
    assert store.jobs.get(cancelled.id).status is JobStatus.CANCELLED
    assert store.jobs.get(pending.id).status is JobStatus.QUEUED  # its worker owns it
    assert store.jobs.get(pending.id).workflow_id == workflow_id_for(pending.id)
    assert reconcile_jobs(store, engine).finished == []  # nothing left to do


def test_retry_transient_retries_only_transient_errors_with_backoff() -> None:
    sleeps: list[float] = []
    calls = {"n": 0}

    def flaky() -> str:
        calls["n"] += 1
        if calls["n"] < 4:
            raise TransientStoreError("database unavailable")
        return "ok"

    assert retry_transient(flaky, sleep=sleeps.append, first_delay_s=0.1) == "ok"
    assert sleeps == pytest.approx([0.1, 0.2, 0.4])
    with pytest.raises(NotFoundError):
        retry_transient(lambda: (_ for _ in ()).throw(NotFoundError("x")), sleep=sleeps.append)
    assert len(sleeps) == 3  # a permanent error is not retried
    with pytest.raises(TransientStoreError):
        retry_transient(
            lambda: (_ for _ in ()).throw(TransientStoreError("down")),
            attempts=3,
            sleep=lambda _: None,
        )


def test_driver_disconnects_count_as_transient() -> None:
    wrapped = OperationalError("SELECT 1", {}, Exception("server closed the connection"))
    assert is_transient(wrapped)
    chained = TransientStoreError("x")
    assert is_transient(chained) and not is_transient(ValueError("x"))


def test_describe_error_names_the_last_cause_of_exhausted_retries() -> None:
    from dbos._error import DBOSMaxStepRetriesExceeded

    exc = DBOSMaxStepRetriesExceeded("mpctune.job.start", 8, [TransientStoreError("gone")])
    assert describe_error(exc) == "TransientStoreError: gone"
