"""Reconciliation: no job is left queued or running once its workflow cannot move it on.

A job row and its DBOS workflow are written in two steps, and a workflow records the job's
outcome in steps of its own; each of those writes is retried on transient database errors,
but a database down for longer than every retry can still leave the two apart:

- the API recorded the job but could not enqueue its workflow (or died in between): the
  job would stay ``queued`` for ever;
- the workflow ended (``ERROR``, ``SUCCESS``, ``CANCELLED``) without recording the outcome:
  the job would stay ``queued`` or ``running`` with no owner.

Every worker runs :func:`reconcile_jobs` from its heartbeat thread; it enqueues a job whose
workflow is missing (enqueueing is idempotent by workflow id) and records the outcome of a
job whose workflow has ended. Each write is a state transition checked by
``store.jobs.update``, so workers reconciling at the same time cannot disagree. Jobs whose
workflow is still enqueued or pending are left alone: a dead worker's are handed back to
the queues by the takeover (:class:`mpctune.jobs.worker.Heartbeat`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any, Protocol

from mpctune.errors import ConflictError, NotFoundError
from mpctune.jobs.engine import WorkflowState, workflow_id_for
from mpctune.store import Store
from mpctune.store.models import utcnow
from mpctune.store.records import JobRecord, JobStatus

_log = logging.getLogger(__name__)
# A job younger than this may still be in the middle of its submission [s].
SUBMIT_GRACE_S = 10.0


class WorkflowEngine(Protocol):
    """The part of :class:`~mpctune.jobs.engine.JobQueueClient` reconciliation uses."""

    def workflow(self, workflow_id: str) -> WorkflowState | None: ...

    def enqueue_job(self, job_id: int, kind: str) -> str: ...


@dataclass
class Reconciled:
    """What one pass did: job ids enqueued, and job ids given their final state."""

    enqueued: list[int] = field(default_factory=list)
    finished: list[int] = field(default_factory=list)


def _final_state(job: JobRecord, state: WorkflowState) -> tuple[JobStatus, dict[str, Any]]:
    """The job's status and fields implied by its ended workflow."""
    if job.cancel_requested:
        return JobStatus.CANCELLED, {"message": "cancelled"}
    if state.status == "SUCCESS" and isinstance(state.output, dict):
        return JobStatus.SUCCEEDED, {"message": "done", "progress": 1.0, "result": state.output}
    reason = state.error or f"its workflow ended {state.status} without recording an outcome"
    return JobStatus.FAILED, {"message": "failed", "error": f"job workflow: {reason}"}


def _finish(store: Store, job: JobRecord, state: WorkflowState) -> bool:
    status, fields = _final_state(job, state)
    if job.status is JobStatus.QUEUED and status is JobStatus.SUCCEEDED:
        status, fields = JobStatus.FAILED, {"message": "failed", "error": "never started"}
    try:
        store.jobs.update(job.id, status=status, **fields)
    except (ConflictError, NotFoundError):  # finished or deleted meanwhile: it is recorded
        return False
    _log.warning("job %d: workflow %s, recorded %s", job.id, state.status, status.value)
    return True


def reconcile_jobs(
    store: Store, engine: WorkflowEngine, *, grace_s: float = SUBMIT_GRACE_S
) -> Reconciled:
    """One pass over the queued and running jobs (see the module docstring).

    Parameters
    ----------
    store : Store
        The application store.
    engine : WorkflowEngine
        The job queue client (reads workflow states, enqueues).
    grace_s : float
        Jobs created less than this long ago are skipped when their workflow is missing:
        their submission may still be enqueueing it [s].

    Returns
    -------
    Reconciled
        What was enqueued and what was finished in this pass.
    """
    done = Reconciled()
    cutoff = utcnow() - timedelta(seconds=grace_s)
    open_jobs = [
        *store.jobs.list(status=JobStatus.QUEUED, limit=1000),
        *store.jobs.list(status=JobStatus.RUNNING, limit=1000),
    ]
    for job in open_jobs:
        workflow_id = job.workflow_id or workflow_id_for(job.id)
        state = engine.workflow(workflow_id)
        if state is None:
            if job.created_at > cutoff:
                continue
            engine.enqueue_job(job.id, job.kind)
            store.jobs.update(job.id, workflow_id=workflow_id)
            done.enqueued.append(job.id)
            _log.warning("job %d had no workflow: enqueued it", job.id)
        elif state.is_final and _finish(store, job, state):
            done.finished.append(job.id)
        elif job.workflow_id is None:  # enqueued, but the API did not record it
            store.jobs.update(job.id, workflow_id=workflow_id)
    return done
