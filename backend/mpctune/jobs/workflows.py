"""The DBOS workflows and steps every worker process registers.

One *job workflow* per job (queue :data:`~mpctune.jobs.engine.JOB_QUEUE`) orchestrates: it
marks the job running, starts *task workflows* on :data:`~mpctune.jobs.engine.TASK_QUEUE`
(one per unit of CPU-bound work: a (region, restart) optimisation, a training run, ...),
waits for them, and records the outcome in ``store.jobs``. Each task is one DBOS step, so
a task finished before a crash is never run again, and a task interrupted by a crash runs
again from its start; whatever a task writes it writes under a unique key
(``store.region_results.put``, trajectory keys), so a re-run cannot duplicate a result.

Importing this module registers the workflows with DBOS; only worker processes import it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

from dbos import DBOS

from mpctune.errors import ConflictError
from mpctune.jobs import tasks
from mpctune.jobs.engine import JOB_WORKFLOW, TASK_QUEUE, TASK_WORKFLOW
from mpctune.jobs.params import JobKind
from mpctune.jobs.progress import JobCancelledError, ProgressReporter, is_cancelled
from mpctune.jobs.runtime import worker_store
from mpctune.store.database import is_transient, retry_transient
from mpctune.store.jobs import JobRepository
from mpctune.store.records import JobRecord, JobStatus

JSON = dict[str, Any]
F = TypeVar("F", bound=Callable[..., Any])
# How often a waiting job polls its tasks' state [s] (DBOS's default is 1 s per wait).
RESULT_POLL_S = 0.25
# Retries of a step that met a transient database error: 0.25 s, 0.5 s, ... capped at 4 s,
# about 20 s in all, which outlasts a database restart or a dropped connection pool.
STEP_ATTEMPTS = 8
STEP_FIRST_RETRY_S = 0.25
STEP_MAX_RETRY_S = 4.0


def durable_step(name: str) -> Callable[[F], F]:
    """``DBOS.step`` retried with backoff on transient database errors (and only those).

    Every step below is idempotent by construction (a read, a state transition that is a
    no-op when repeated, a write under a unique key), so running it again after an error
    that may have struck after its commit is safe.
    """
    step = DBOS.step(
        name=name,
        retries_allowed=True,
        max_attempts=STEP_ATTEMPTS,
        interval_seconds=STEP_FIRST_RETRY_S,
        backoff_rate=2.0,
        max_interval_seconds=STEP_MAX_RETRY_S,
        should_retry=is_transient,
    )
    return cast(Callable[[F], F], step)


def root_cause(exc: BaseException) -> BaseException:
    """The last underlying error of a step that ran out of retries (else ``exc``)."""
    errors = getattr(exc, "errors", None)
    if type(exc).__name__ == "DBOSMaxStepRetriesExceeded" and errors:
        last: BaseException = errors[-1]
        return last
    return exc


def describe_error(exc: BaseException) -> str:
    """A readable one-line message for a job's ``error`` field."""
    exc = root_cause(exc)
    text = str(exc).strip() or "no detail"
    return f"{type(exc).__name__}: {text}"


class RetryingJobs:
    """``store.jobs`` reads and progress writes, each retried on transient errors.

    What a task's progress reporter uses: a dropped connection during a progress write must
    not fail (and re-run) the whole task.
    """

    def __init__(self, jobs: JobRepository) -> None:
        self._jobs = jobs

    def get(self, job_id: int) -> JobRecord:
        """The job (retried)."""
        return retry_transient(lambda: self._jobs.get(job_id))

    def update(
        self, job_id: int, *, progress: float | None = None, message: str | None = None
    ) -> JobRecord:
        """Record progress (retried; writing the same progress twice is harmless)."""
        return retry_transient(
            lambda: self._jobs.update(job_id, progress=progress, message=message)
        )


# ---------------------------------------------------------------- steps on store.jobs


@durable_step("mpctune.job.start")
def _start(job_id: int) -> JSON | None:
    """Mark the job running and return its params; None if it was cancelled (or finished)
    before it started."""
    jobs = worker_store().jobs
    job = jobs.get(job_id)
    if job.status is JobStatus.RUNNING:
        return job.params  # a recovered run after a crash, or a retry after the commit
    if job.status is not JobStatus.QUEUED or is_cancelled(job):
        return None
    try:
        jobs.update(job_id, status=JobStatus.RUNNING, progress=0.0, message="started")
    except ConflictError:  # cancelled between the read and the write
        return None
    return job.params


@durable_step("mpctune.job.progress")
def _progress(job_id: int, fraction: float, message: str) -> None:
    worker_store().jobs.update(job_id, progress=fraction, message=message)


@durable_step("mpctune.job.finish")
def _finish(job_id: int, status: str, result: JSON | None, error: str | None) -> None:
    """Record the final state, unless a cancel got there first (repeating it is a no-op)."""
    jobs = worker_store().jobs
    job = jobs.get(job_id)
    if is_cancelled(job) or job.status.is_terminal:
        return
    message = "done" if status == JobStatus.SUCCEEDED.value else "failed"
    progress = 1.0 if status == JobStatus.SUCCEEDED.value else None
    try:
        jobs.update(
            job_id,
            status=JobStatus(status),
            progress=progress,
            message=message,
            result=result,
            error=error,
        )
    except ConflictError:  # cancelled in the meantime: the cancel wins
        return


@durable_step("mpctune.job.cancelled")
def _cancelled(job_id: int) -> bool:
    return is_cancelled(worker_store().jobs.get(job_id))


# ---------------------------------------------------------------- task workflow


@durable_step("mpctune.task.run")
def _run_task(job_id: int, task: str, args: JSON, span: list[float] | None) -> JSON:
    # Retrying the whole task after a transient error is safe: a task writes its results
    # under unique keys (store.region_results.put, trajectory keys, model names).
    store = worker_store()
    reporter = ProgressReporter(
        RetryingJobs(store.jobs),
        job_id,
        span=(span[0], span[1]) if span else (0.0, 1.0),
        record=span is not None,
    )
    reporter.check_cancelled()
    return tasks.run(store, job_id, task, args, reporter)


@DBOS.workflow(name=TASK_WORKFLOW)
def task_workflow(job_id: int, task: str, args: JSON, span: list[float] | None) -> JSON:
    """One unit of CPU-bound work of job ``job_id`` (see :mod:`mpctune.jobs.tasks`).

    ``span`` is the part of the job's progress this task reports, or None when the
    parent records progress itself (tasks running side by side).
    """
    return _run_task(job_id, task, args, span)


def _start_task(job_id: int, task: str, args: JSON, span: list[float] | None) -> Any:
    return DBOS.enqueue_workflow(TASK_QUEUE, task_workflow, job_id, task, args, span)


# ---------------------------------------------------------------- orchestration per kind


def _single_task(job_id: int, task: str, params: JSON) -> JSON:
    result: JSON = _start_task(job_id, task, params, [0.0, 1.0]).get_result(
        polling_interval_sec=RESULT_POLL_S
    )
    return result


def _tune(job_id: int, params: JSON) -> JSON:
    """Initial batch per region, then one task per (region, restart), then the polish rounds
    (one task per region and a drive-cycle guard per round; none without an engine
    stand-in in the plant set), then assemble.

    Every region's initial task is queued at once; a region's restarts are queued as soon as
    its plan is known (in region order, so a replay after a crash takes the same path).
    """
    plan: JSON = _start_task(job_id, "tune_plan", params, None).get_result(
        polling_interval_sec=RESULT_POLL_S
    )
    regions = [int(r) for r in plan["regions"]]
    restarts = int(plan["restarts"])
    rounds = int(plan.get("polish_rounds_run", 0))
    total = len(regions) + len(plan["units"]) + rounds * (len(regions) + 1)
    initial = [_start_task(job_id, "tune_initial", {**plan, "region": r}, None) for r in regions]
    handles: list[Any] = []
    done = 0

    def finished(what: str) -> None:
        nonlocal done
        done += 1
        _progress(job_id, 0.9 * done / total, f"{what} ({done}/{total} tasks)")

    polished: JSON | None = None
    try:
        for region, handle in zip(regions, initial, strict=True):
            region_plan: JSON = handle.get_result(polling_interval_sec=RESULT_POLL_S)
            finished(f"region {region}: initial batch scored")
            handles += [
                _start_task(
                    job_id,
                    "tune_region",
                    {**plan, "region": region, "restart": k, "plan": region_plan["plan"]},
                    None,
                )
                for k in range(restarts)
            ]
        for handle in handles:
            unit: JSON = handle.get_result(polling_interval_sec=RESULT_POLL_S)
            finished(f"region {unit['region']}: restart {unit['restart']} tuned")
        for k in range(rounds):
            polished = _polish_round(job_id, plan, k, rounds, polished, handles, finished)
    except Exception:  # a task failed: stop the siblings that have not run yet
        for handle in [*initial, *handles]:
            DBOS.cancel_workflow(handle.get_workflow_id())
        raise
    assembled: JSON = _start_task(
        job_id, "tune_assemble", {**plan, "polished": polished}, [0.9, 1.0]
    ).get_result(polling_interval_sec=RESULT_POLL_S)
    return assembled


def _polish_round(
    job_id: int,
    plan: JSON,
    k: int,
    rounds: int,
    polished: JSON | None,
    handles: list[Any],
    finished: Callable[[str], None],
) -> JSON:
    """Polish round ``k``: one ``tune_polish`` task per region about the last round's set
    (``polished``; None before the first round), then ``tune_guard``.  Returns the set after
    the round and every round so far; the tasks started are appended to ``handles``."""
    label = f"polish round {k + 1}/{rounds}"
    current = None if polished is None else polished["weights"]
    started = [
        _start_task(
            job_id,
            "tune_polish",
            {
                **plan,
                "region": r,
                "round": k,
                "weights": None if current is None else current[str(r)],
            },
            None,
        )
        for r in plan["regions"]
    ]
    handles += started
    polishes = []
    for handle in started:
        polishes.append(handle.get_result(polling_interval_sec=RESULT_POLL_S))
        finished(f"{label}: region {polishes[-1]['region']} polished")
    guard = _start_task(job_id, "tune_guard", {**plan, "polishes": polishes}, None)
    handles.append(guard)
    guarded: JSON = guard.get_result(polling_interval_sec=RESULT_POLL_S)
    finished(f"{label}: drive cycle checked, polish kept in regions {guarded['kept'] or 'none'}")
    earlier = [] if polished is None else polished["rounds"]
    return {"weights": guarded["weights"], "rounds": [*earlier, guarded["round"]]}


def _orchestrate(job_id: int, kind: str, params: JSON) -> JSON:
    if kind == "campaign":  # rounds of child jobs (mpctune.jobs.campaign_flow)
        from mpctune.jobs.campaign_flow import orchestrate

        return orchestrate(job_id, params)
    if kind == "refine":  # bench iterations (mpctune.jobs.refine_flow)
        from mpctune.jobs.refine_flow import orchestrate as refine

        return refine(job_id, params)
    if JobKind(kind) is JobKind.TUNE:
        return _tune(job_id, params)
    return _single_task(job_id, JobKind(kind).value, params)


def _fail(job_id: int, exc: BaseException) -> None:
    """Record the job failed with ``exc`` as its reason (a cancel still wins)."""
    _finish(job_id, JobStatus.FAILED.value, None, describe_error(exc))


def _was_cancelled(job_id: int, exc: BaseException) -> bool:
    if isinstance(root_cause(exc), JobCancelledError):
        return True
    try:
        return _cancelled(job_id)
    except Exception:  # the database is gone for good: record the failure if it can be
        return False


@DBOS.workflow(name=JOB_WORKFLOW)
def job_workflow(job_id: int, kind: str) -> JSON | None:
    """Run job ``job_id`` of ``kind`` to a final state recorded in ``store.jobs``.

    Every path out of here records the outcome, including a failure to start: marking the
    job running is a step retried on transient errors, and if it still fails the job is
    recorded failed with the reason. Should even that record fail (the database down for
    longer than every retry), the workflow ends in ERROR and the workers' reconciliation
    (:mod:`mpctune.jobs.reconcile`) records it. Returns the job's result links (None when
    it failed or was cancelled).
    """
    try:
        params = _start(job_id)
    except Exception as exc:
        _fail(job_id, exc)
        return None
    if params is None:
        return None
    try:
        result = _orchestrate(job_id, kind, params)
    except Exception as exc:
        if _was_cancelled(job_id, exc):
            raise
        _fail(job_id, exc)
        return None
    _finish(job_id, JobStatus.SUCCEEDED.value, result, None)
    return result
