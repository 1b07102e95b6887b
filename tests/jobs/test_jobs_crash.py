"""Crash safety: kill -9 the worker in the middle of a tuning job, restart, exactly once;
and a dead worker that never comes back, taken over by another (by hand or automatically)."""

from __future__ import annotations

import time

import pytest

from mpctune.jobs.service import submit_job
from mpctune.store import JobStatus, Store

from .conftest import Workers, is_finished, wait_for

N_REGIONS = 12
TUNE = {"n_initial": 3, "iterations": 5, "seed": 5}
# Fast heartbeats, so that a dead worker is found within seconds.
QUICK_TAKEOVER = {"MPCTUNE_WORKER_HEARTBEAT_S": "0.5", "MPCTUNE_WORKER_STALE_S": "3"}


def _wait_partial(store: Store, job_id: int, workers: Workers, timeout_s: float) -> int:
    """Wait until some but not all region results exist; return how many."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        n = len(store.region_results.list(job_id))
        if n >= 2:
            assert n < N_REGIONS, "the job finished before the kill: raise the budget"
            return n
        time.sleep(0.05)
    job = store.jobs.get(job_id)
    pytest.fail(f"no region results after {timeout_s} s: {job}\n{workers.logs()}")


@pytest.mark.slow
def test_kill_9_mid_tuning_resumes_with_each_result_once(
    store: Store, workers: Workers, cost_model_id: int
) -> None:
    workers.start("w0")
    job = submit_job(
        store, kind="tune", params={"cost_model_id": cost_model_id, **TUNE}, submitted_by=None
    )
    n_before = _wait_partial(store, job.id, workers, timeout_s=90)
    before = {(r.region, r.restart): r.id for r in store.region_results.list(job.id)}
    workers.kill("w0")
    assert store.jobs.get(job.id).status is JobStatus.RUNNING
    assert 2 <= n_before < N_REGIONS

    workers.start("w0")  # same executor id: it recovers the workflows it left pending
    workers.start("w1")  # a second worker shares the remaining tasks
    done = wait_for(store, job.id, is_finished, timeout_s=240, describe=workers.logs)
    assert done.status is JobStatus.SUCCEEDED, done.error

    results = store.region_results.list(job.id)
    keys = [(r.region, r.restart) for r in results]
    assert sorted(keys) == [(r, 0) for r in range(N_REGIONS)]  # every region, exactly once
    # Results written before the crash were kept, not recomputed into new rows.
    assert all({(r.region, r.restart): r.id for r in results}[k] == i for k, i in before.items())
    assert done.result is not None
    controller = store.controller_sets.get(int(done.result["controller_set_id"]))
    assert [e["region"] for e in controller.regions] == list(range(N_REGIONS))
    assert controller.responses is not None and len(controller.responses) == N_REGIONS
    assert done.progress == 1.0


@pytest.mark.slow
def test_a_dead_workers_job_is_adopted_by_another(
    store: Store, workers: Workers, cost_model_id: int, database_url: str
) -> None:
    if not database_url.startswith("sqlite"):
        pytest.skip("the PostgreSQL path is the crash test's; one backend keeps this short")
    workers.start("gone")
    params = {"cost_model_id": cost_model_id, **TUNE, "regions": [0, 3, 6, 9]}
    job = submit_job(store, kind="tune", params=params, submitted_by=None)
    wait_for(store, job.id, lambda j: len(store.region_results.list(j.id)) >= 1, timeout_s=90)
    workers.kill("gone")  # and it never comes back under that id
    workers.start("heir", "--adopt", "gone")
    done = wait_for(store, job.id, is_finished, timeout_s=240, describe=workers.logs)
    assert done.status is JobStatus.SUCCEEDED, done.error
    keys = sorted((r.region, r.restart) for r in store.region_results.list(job.id))
    assert keys == [(0, 0), (3, 0), (6, 0), (9, 0)]


@pytest.mark.slow
def test_a_dead_workers_job_is_taken_over_automatically(
    store: Store, workers: Workers, cost_model_id: int
) -> None:
    workers.start("gone", env=QUICK_TAKEOVER)
    params = {"cost_model_id": cost_model_id, **TUNE, "regions": [1, 4, 7, 10]}
    job = submit_job(store, kind="tune", params=params, submitted_by=None)
    wait_for(store, job.id, lambda j: j.status is JobStatus.RUNNING, timeout_s=90)
    # "gone" alone runs the job's workflow; the heir only comes up now.
    heir = workers.start("heir", env=QUICK_TAKEOVER)
    deadline = time.monotonic() + 60
    while {w.executor_id for w in store.workers.list()} != {"heir", "gone"}:
        assert time.monotonic() < deadline, workers.logs()
        time.sleep(0.1)
    workers.kill("gone")  # its job workflow and any task it held are now orphaned
    assert store.jobs.get(job.id).status is JobStatus.RUNNING, "raise the budget"
    done = wait_for(store, job.id, is_finished, timeout_s=240, describe=workers.logs)
    assert done.status is JobStatus.SUCCEEDED, done.error
    keys = sorted((r.region, r.restart) for r in store.region_results.list(job.id))
    assert keys == [(1, 0), (4, 0), (7, 0), (10, 0)]
    assert heir.poll() is None
    assert "gone silent for over 3 s: taking over" in workers.logs().replace("worker ", "")
    assert [w.executor_id for w in store.workers.list()] == ["heir"]  # the dead one's row went
