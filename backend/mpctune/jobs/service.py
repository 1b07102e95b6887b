"""Submitting and cancelling jobs: the two service functions the REST API calls.

Both run in the API process and touch only the databases: the job row in ``store.jobs`` and
the workflow row in the DBOS system database. No job code runs here; worker processes
(``mpctune worker``) dequeue and execute the workflows.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mpctune.errors import ConflictError
from mpctune.jobs.engine import JobEngineError, job_queue_client, system_database_url
from mpctune.jobs.params import parse_kind, validate_params
from mpctune.store import Store
from mpctune.store.records import JobRecord, JobStatus


def store_system_url(store: Store, override: str | None = None) -> str:
    """The DBOS system database that belongs to ``store``'s application database.

    Parameters
    ----------
    store : Store
        The application store.
    override : str or None
        Explicit system database URL (``Settings.dbos_system_database_url``); when None it
        is derived with :func:`~mpctune.jobs.engine.system_database_url`.
    """
    # The full URL (the store's ``url`` property hides the password).
    url = store.database.engine.url.render_as_string(hide_password=False)
    return system_database_url(url, override)


def submit_job(
    store: Store,
    *,
    kind: str,
    params: Mapping[str, Any] | None,
    submitted_by: int | None,
    system_url: str | None = None,
) -> JobRecord:
    """Validate, record and enqueue a job; it runs later in a worker process.

    Parameters
    ----------
    store : Store
        The application store.
    kind : str
        ``generate``, ``train``, ``tune`` or ``validate``.
    params : mapping or None
        The kind's parameters (docs/api.md); defaults fill omitted fields.
    submitted_by : int or None
        Id of the submitting user.
    system_url : str or None
        DBOS system database URL, ``Settings.dbos_system_database_url`` (default: derived
        from the store, see :func:`store_system_url`).

    Returns
    -------
    JobRecord
        The queued job, with its ``workflow_id`` and normalised ``params``.

    Raises
    ------
    InvalidInputError
        Unknown kind or invalid parameters (the message names each field).
    JobEngineError
        The job could not be enqueued; the job row is then marked failed with the reason.
    """
    job_kind = parse_kind(kind)
    parsed = validate_params(job_kind, params)
    job = store.jobs.create(job_kind.value, parsed.model_dump(mode="json"), submitted_by)
    try:
        client = job_queue_client(store_system_url(store, system_url))
        workflow_id = client.enqueue_job(job.id, job_kind.value)
    except JobEngineError as exc:
        store.jobs.update(job.id, status=JobStatus.FAILED, error=str(exc), message="failed")
        raise
    return store.jobs.update(job.id, workflow_id=workflow_id)


def cancel_job(store: Store, *, job_id: int, system_url: str | None = None) -> JobRecord:
    """Cancel a queued or running job and every task it started.

    A queued job never starts; a running one stops at its tasks' next progress point (the
    tasks check the job's ``cancel_requested`` flag), and no task that has not started yet
    will start.

    Parameters
    ----------
    store : Store
        The application store.
    job_id : int
        The job.
    system_url : str or None
        DBOS system database URL (default: derived from the store).

    Returns
    -------
    JobRecord
        The job, now ``cancelled``.

    Raises
    ------
    NotFoundError
        No such job.
    ConflictError
        The job has already finished (succeeded, failed or cancelled).
    """
    job = store.jobs.request_cancel(job_id)
    if job.workflow_id is not None:
        job_queue_client(store_system_url(store, system_url)).cancel(job.workflow_id)
    try:
        return store.jobs.update(job_id, status=JobStatus.CANCELLED, message="cancelled")
    except ConflictError:
        # It finished between the request and now (the worker's final write won).
        final = store.jobs.get(job_id)
        raise ConflictError(f"job {job_id} already {final.status.value}") from None
