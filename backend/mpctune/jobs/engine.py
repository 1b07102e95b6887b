"""The durable-execution engine: DBOS Transact configuration, queues and the enqueue client.

Jobs are DBOS workflows stored in a *system database* beside the application database:

- SQLite application database ``sqlite:///dir/name.db`` → system database
  ``sqlite:///dir/name.dbos.sqlite`` (a separate file, so the application's Alembic history
  never sees DBOS's tables; WAL, safe for several local processes);
- PostgreSQL application database → the same database, DBOS's tables in its own ``dbos``
  schema (queues then use ``FOR UPDATE SKIP LOCKED``, so workers on any machine share them).

``Settings.dbos_system_database_url`` overrides the derivation.

Two queues: :data:`JOB_QUEUE` holds one orchestrating workflow per job (light: it marks the
job running, fans out tasks, waits, records the outcome); :data:`TASK_QUEUE` holds the
CPU-bound tasks (a region × restart optimisation, a training run, ...), one at a time per
worker process, so ``N`` worker processes use ``N`` cores.

The API process never executes workflows: it only inserts them with a
:class:`dbos.DBOSClient` (:class:`JobQueueClient`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import PurePosixPath
from typing import Any

from mpctune.errors import InvalidInputError, MpctuneError

APP_NAME = "mpctune"
# All workers and clients share one application version, so any worker may dequeue any job
# and a restarted worker recovers its own pending workflows. Bump it when the workflow code
# changes in a way that cannot replay old histories.
APP_VERSION = "mpctune-jobs-3"
JOB_QUEUE = "mpctune_jobs"
TASK_QUEUE = "mpctune_tasks"
JOB_WORKFLOW = "mpctune.job"
TASK_WORKFLOW = "mpctune.task"
DBOS_SCHEMA = "dbos"
# Orchestrators mostly wait, so a worker runs several; tasks are CPU-bound: one per process.
JOB_WORKER_CONCURRENCY = 4
TASK_WORKER_CONCURRENCY = 1
QUEUE_POLLING_INTERVAL_S = 0.5


class JobEngineError(MpctuneError, RuntimeError):
    """The durable-job engine (DBOS system database, queue) could not do what was asked."""


@dataclass(frozen=True)
class WorkflowState:
    """What the engine knows of one workflow.

    Attributes
    ----------
    status : str
        DBOS's status string (``ENQUEUED``, ``PENDING``, ``SUCCESS``, ``ERROR``,
        ``CANCELLED``, ``MAX_RECOVERY_ATTEMPTS_EXCEEDED``, ...).
    executor_id : str or None
        The worker that runs (or last ran) it.
    output : object
        Its return value once ``SUCCESS``.
    error : str or None
        Its error once ``ERROR``, as one line.
    """

    status: str
    executor_id: str | None
    output: Any
    error: str | None

    @property
    def is_final(self) -> bool:
        """Whether the workflow will not run again by itself."""
        return self.status in ("SUCCESS", "ERROR", "CANCELLED", "MAX_RECOVERY_ATTEMPTS_EXCEEDED")


def system_database_url(database_url: str, override: str | None = None) -> str:
    """The DBOS system database URL for an application database.

    Parameters
    ----------
    database_url : str
        SQLAlchemy URL of the application database.
    override : str or None
        An explicit system database URL (``Settings.dbos_system_database_url``), used as is.

    Returns
    -------
    str
        ``sqlite:///<dir>/<stem>.dbos.sqlite`` next to a SQLite file; the same URL for
        PostgreSQL (DBOS keeps its tables in the ``dbos`` schema).

    Raises
    ------
    InvalidInputError
        An in-memory SQLite database (workers in other processes could never see it) or an
        unsupported URL scheme.

    Examples
    --------
    >>> system_database_url("sqlite:///./data/mpctune.db")
    'sqlite:///data/mpctune.dbos.sqlite'
    >>> system_database_url("postgresql+psycopg://u@h:5432/app")
    'postgresql+psycopg://u@h:5432/app'
    """
    if override:
        return override
    if database_url.startswith(("postgresql://", "postgresql+psycopg://")):
        return database_url
    prefix = "sqlite:///"
    if not database_url.startswith("sqlite://"):
        raise InvalidInputError(f"database_url: unsupported for durable jobs: {database_url!r}")
    path = database_url[len(prefix) :].split("?", 1)[0] if database_url.startswith(prefix) else ""
    if path in ("", ":memory:"):
        raise InvalidInputError(
            "database_url: an in-memory SQLite database cannot be shared with worker processes"
        )
    file = PurePosixPath(path)
    return prefix + str(file.with_name(file.stem + ".dbos.sqlite"))


def workflow_id_for(job_id: int) -> str:
    """The DBOS workflow id of job ``job_id`` (stable: enqueueing twice cannot run it twice)."""
    return f"mpctune-job-{job_id}"


@dataclass(frozen=True)
class EngineConfig:
    """How a process talks to the durable-job engine.

    Attributes
    ----------
    system_url : str
        DBOS system database URL (see :func:`system_database_url`).
    executor_id : str
        This worker's identity; a worker restarted with the same id recovers the workflows
        it was running when it died. Must be unique among live workers.
    """

    system_url: str
    executor_id: str = "local"

    def dbos_config(self, log_level: str = "WARNING") -> dict[str, Any]:
        """The ``DBOSConfig`` mapping for a worker process."""
        return {
            "name": APP_NAME,
            "system_database_url": self.system_url,
            "executor_id": self.executor_id,
            "application_version": APP_VERSION,
            "log_level": log_level.upper(),
            "dbos_system_schema": DBOS_SCHEMA,
        }


def prepare_system_database(system_url: str) -> None:
    """Create or migrate the DBOS system database (idempotent, takes DBOS's migration lock)."""
    from dbos import DBOS

    try:
        DBOS.migrate(system_url, schema=DBOS_SCHEMA)
    except Exception as exc:  # DBOS and driver errors alike: report, do not leak a trace
        raise JobEngineError(f"cannot prepare the job system database: {exc}") from exc


class JobQueueClient:
    """Inserts and cancels job workflows without running any (the API process's side).

    Parameters
    ----------
    system_url : str
        DBOS system database URL; it is created or migrated first.
    """

    def __init__(self, system_url: str) -> None:
        from dbos import DBOSClient

        prepare_system_database(system_url)
        self.system_url = system_url
        self._client = DBOSClient(
            system_database_url=system_url,
            application_name=APP_NAME,
            dbos_system_schema=DBOS_SCHEMA,
        )

    def enqueue_job(self, job_id: int, kind: str) -> str:
        """Put job ``job_id`` of ``kind`` on the job queue; returns its workflow id."""
        options: Any = {
            "workflow_name": JOB_WORKFLOW,
            "queue_name": JOB_QUEUE,
            "workflow_id": workflow_id_for(job_id),
            "app_version": APP_VERSION,
        }
        try:
            handle: Any = self._client.enqueue(options, job_id, kind)
        except Exception as exc:
            raise JobEngineError(f"cannot enqueue job {job_id}: {exc}") from exc
        return str(handle.get_workflow_id())

    def cancel(self, workflow_id: str) -> None:
        """Cancel a job's workflow and, recursively, every task it started."""
        try:
            self._client.cancel_workflow(workflow_id, cancel_children=True)
        except Exception as exc:
            raise JobEngineError(f"cannot cancel workflow {workflow_id}: {exc}") from exc

    def workflow(self, workflow_id: str) -> WorkflowState | None:
        """The state of a workflow, or None when the engine has no such workflow.

        Raises
        ------
        JobEngineError
            The system database could not be read (unlike None: the workflow may exist).
        """
        try:
            found: list[Any] = self._client.list_workflows(workflow_ids=[workflow_id])
        except Exception as exc:
            raise JobEngineError(f"cannot read workflow {workflow_id}: {exc}") from exc
        if not found:
            return None
        status = found[0]
        error = status.error
        return WorkflowState(
            status=str(status.status),
            executor_id=status.executor_id,
            output=status.output,
            error=None if error is None else f"{type(error).__name__}: {error}",
        )

    def status(self, workflow_id: str) -> str | None:
        """DBOS's status string of a workflow (``ENQUEUED``, ``PENDING``, ...), None if unknown."""
        try:
            handle: Any = self._client.retrieve_workflow(workflow_id)
            return str(handle.get_status().status)
        except Exception:  # unknown id, or the system database unreachable
            return None

    def close(self) -> None:
        """Release the client's connections."""
        self._client.destroy()


_clients: dict[str, JobQueueClient] = {}
_clients_lock = threading.Lock()


def job_queue_client(system_url: str) -> JobQueueClient:
    """The process's :class:`JobQueueClient` for ``system_url`` (created once, then reused)."""
    with _clients_lock:
        client = _clients.get(system_url)
        if client is None:
            client = JobQueueClient(system_url)
            _clients[system_url] = client
        return client


def close_job_queue_clients() -> None:
    """Close every cached client (tests and process shutdown)."""
    with _clients_lock:
        for client in _clients.values():
            client.close()
        _clients.clear()
