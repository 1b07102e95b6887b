"""Submitting and cancelling jobs: the two service functions the REST API calls.

Both run in the API process and touch only the databases: the job row in ``store.jobs`` and
the workflow row in the DBOS system database. No job code runs here; worker processes
(``mpctune worker``) dequeue and execute the workflows.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Mapping
from typing import Any

from mpctune.errors import ConflictError
from mpctune.jobs.admission import Quotas, check_quotas, check_references
from mpctune.jobs.engine import JobEngineError, job_queue_client, system_database_url
from mpctune.jobs.params import parse_kind, validate_params
from mpctune.store import Store
from mpctune.store.database import StoreError, retry_transient
from mpctune.store.records import JobRecord, JobStatus

_log = logging.getLogger(__name__)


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
    client_key: str | None = None,
    quotas: Quotas | None = None,
) -> JobRecord:
    """Validate, record and enqueue a job; it runs later in a worker process.

    Idempotent by ``client_key``: a second call with the submitter's same key returns the
    job the first one recorded (queued once, run once). Transient database errors are
    retried; once the job is recorded it is returned even if enqueueing it kept failing,
    since the workers' reconciliation (:mod:`mpctune.jobs.reconcile`) enqueues any job
    left without a workflow.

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
    client_key : str or None
        The client's idempotency key (None: every call is a new job).
    quotas : Quotas or None
        Limits on open jobs and on a job's size (default: :meth:`Quotas.from_environment`).

    Returns
    -------
    JobRecord
        The queued job, with its ``workflow_id`` (once enqueued) and normalised ``params``.

    Raises
    ------
    InvalidInputError
        Unknown kind, invalid parameters, a referenced object that does not exist, or a
        job larger than the quota (the message names each field).
    ConflictError
        ``client_key`` was used before for another kind or other params, or a
        precondition fails (no cost model to tune against, too few labels to train on).
    QuotaExceededError
        The submitter (or everyone) already has as many open jobs as allowed.
    StoreError
        The job could not be recorded (nothing was queued).
    """
    job_kind = parse_kind(kind)
    parsed = validate_params(job_kind, params)
    # A repeated submission returns its job whatever the quotas say now.
    if client_key is None or store.jobs.by_client_key(submitted_by, client_key) is None:
        check_references(store, job_kind, parsed)
        check_quotas(store, job_kind, parsed, submitted_by, quotas or Quotas.from_environment())
    return record_and_enqueue(
        store,
        kind=job_kind.value,
        params=parsed.model_dump(mode="json"),
        submitted_by=submitted_by,
        system_url=system_url,
        client_key=client_key,
    )


def record_and_enqueue(
    store: Store,
    *,
    kind: str,
    params: dict[str, Any],
    submitted_by: int | None,
    system_url: str | None,
    client_key: str | None,
) -> JobRecord:
    """Record a validated, admitted job once (by client key) and enqueue it.

    Once recorded the job is returned even if enqueueing it kept failing: the workers'
    reconciliation enqueues any job left without a workflow.
    """
    # A server-side key when the client gave none, so retrying a create whose commit may
    # have succeeded cannot record the job twice.
    key = client_key if client_key is not None else f"server-{uuid.uuid4().hex}"
    job, _ = retry_transient(
        lambda: store.jobs.create_once(kind, params, submitted_by, client_key=key)
    )
    if job.status is not JobStatus.QUEUED or job.workflow_id is not None:
        return job  # a repeated submission: already enqueued (or already past the queue)
    try:
        client = job_queue_client(store_system_url(store, system_url))
        workflow_id = retry_transient(lambda: client.enqueue_job(job.id, kind))
        return retry_transient(lambda: store.jobs.update(job.id, workflow_id=workflow_id))
    except (JobEngineError, StoreError) as exc:
        _log.warning("job %d recorded, enqueue deferred to the workers: %s", job.id, exc)
        return job


def cancel_job(
    store: Store,
    *,
    job_id: int,
    system_url: str | None = None,
    by: int | None = None,
    own_only: bool = False,
) -> JobRecord:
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
    by : int or None
        The user cancelling (recorded as ``cancelled_by`` and in the audit trail).
    own_only : bool
        Only the job's submitter may cancel it (engineers; admins may cancel any).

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
    PermissionDeniedError
        ``own_only`` and another user submitted the job.
    """
    job = store.jobs.request_cancel(job_id, by=by, own_only=own_only)
    # A job not enqueued yet has no workflow to cancel: it is marked cancelled below, and
    # the reconciliation only enqueues queued jobs.
    if job.workflow_id is not None:
        job_queue_client(store_system_url(store, system_url)).cancel(job.workflow_id)
    try:
        return store.jobs.update(job_id, status=JobStatus.CANCELLED, message="cancelled")
    except ConflictError:
        # It finished between the request and now (the worker's final write won).
        final = store.jobs.get(job_id)
        raise ConflictError(f"job {job_id} already {final.status.value}") from None
