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

from typing import Any

from dbos import DBOS

from mpctune.errors import ConflictError
from mpctune.jobs import tasks
from mpctune.jobs.engine import JOB_WORKFLOW, TASK_QUEUE, TASK_WORKFLOW
from mpctune.jobs.params import JobKind
from mpctune.jobs.progress import JobCancelledError, ProgressReporter, is_cancelled
from mpctune.jobs.runtime import worker_store
from mpctune.store.records import JobStatus

JSON = dict[str, Any]
# How often a waiting job polls its tasks' state [s] (DBOS's default is 1 s per wait).
RESULT_POLL_S = 0.25


def describe_error(exc: BaseException) -> str:
    """A readable one-line message for a job's ``error`` field."""
    text = str(exc).strip() or "no detail"
    return f"{type(exc).__name__}: {text}"


# ---------------------------------------------------------------- steps on store.jobs


@DBOS.step(name="mpctune.job.start")
def _start(job_id: int) -> bool:
    """Mark the job running; False if it was cancelled (or finished) before it started."""
    jobs = worker_store().jobs
    job = jobs.get(job_id)
    if job.status is JobStatus.RUNNING:
        return True  # a recovered run after a crash
    if job.status is not JobStatus.QUEUED or is_cancelled(job):
        return False
    try:
        jobs.update(job_id, status=JobStatus.RUNNING, progress=0.0, message="started")
    except ConflictError:  # cancelled between the read and the write
        return False
    return True


@DBOS.step(name="mpctune.job.progress")
def _progress(job_id: int, fraction: float, message: str) -> None:
    worker_store().jobs.update(job_id, progress=fraction, message=message)


@DBOS.step(name="mpctune.job.finish")
def _finish(job_id: int, status: str, result: JSON | None, error: str | None) -> None:
    """Record the final state, unless a cancel got there first."""
    jobs = worker_store().jobs
    if is_cancelled(jobs.get(job_id)):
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


@DBOS.step(name="mpctune.job.cancelled")
def _cancelled(job_id: int) -> bool:
    return is_cancelled(worker_store().jobs.get(job_id))


# ---------------------------------------------------------------- task workflow


@DBOS.step(name="mpctune.task.run")
def _run_task(job_id: int, task: str, args: JSON, span: list[float] | None) -> JSON:
    store = worker_store()
    reporter = ProgressReporter(
        store.jobs,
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
    """Initial batch per region, then one task per (region, restart), then assemble.

    Every region's initial task is queued at once; a region's restarts are queued as soon as
    its plan is known (in region order, so a replay after a crash takes the same path).
    """
    plan: JSON = _start_task(job_id, "tune_plan", params, None).get_result(
        polling_interval_sec=RESULT_POLL_S
    )
    regions = [int(r) for r in plan["regions"]]
    restarts = int(plan["restarts"])
    total = len(regions) + len(plan["units"])
    initial = [_start_task(job_id, "tune_initial", {**plan, "region": r}, None) for r in regions]
    handles: list[Any] = []
    done = 0

    def finished(what: str) -> None:
        nonlocal done
        done += 1
        _progress(job_id, 0.9 * done / total, f"{what} ({done}/{total} tasks)")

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
    except Exception:  # a task failed: stop the siblings that have not run yet
        for handle in [*initial, *handles]:
            DBOS.cancel_workflow(handle.get_workflow_id())
        raise
    assembled: JSON = _start_task(job_id, "tune_assemble", plan, [0.9, 1.0]).get_result(
        polling_interval_sec=RESULT_POLL_S
    )
    return assembled


def _orchestrate(job_id: int, kind: JobKind, params: JSON) -> JSON:
    if kind is JobKind.TUNE:
        return _tune(job_id, params)
    return _single_task(job_id, kind.value, params)


@DBOS.workflow(name=JOB_WORKFLOW)
def job_workflow(job_id: int, kind: str) -> JSON | None:
    """Run job ``job_id`` of ``kind`` to a final state recorded in ``store.jobs``.

    Returns the job's result links (None when it failed or was cancelled).
    """
    if not _start(job_id):
        return None
    params = worker_store().jobs.get(job_id).params
    try:
        result = _orchestrate(job_id, JobKind(kind), params)
    except Exception as exc:
        if isinstance(exc, JobCancelledError) or _cancelled(job_id):
            raise
        _finish(job_id, JobStatus.FAILED.value, None, describe_error(exc))
        return None
    _finish(job_id, JobStatus.SUCCEEDED.value, result, None)
    return result
