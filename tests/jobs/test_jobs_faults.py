"""Fault injection on both databases: connection drops at job pickup, during tune tasks and
at completion, a job whose enqueue was lost, and kill -9 of one of two ``mpctune worker``
processes started exactly as the README says, and kill -9 of the whole service.

A *drop* is, on PostgreSQL, ``pg_terminate_backend`` of every backend of the test database
but the dropping one (the workers' application and DBOS connections alike); on SQLite,
``SIGUSR1`` to each worker started with ``MPCTUNE_FAULT_INJECTION=1``, which makes every
connection it holds fail its next statement as a closed one would
(:mod:`mpctune.store.faults`).

Each test asserts: the job ends ``succeeded``, every result is stored exactly once, and
no job is left queued or running.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import psycopg
import pytest

from mpctune.jobs.engine import job_queue_client, system_database_url, workflow_id_for
from mpctune.jobs.service import submit_job
from mpctune.store import JobRecord, JobStatus, Store
from mpctune.store.database import retry_transient

from .conftest import Workers, is_finished

pytestmark = pytest.mark.slow

T = TypeVar("T")
# Fault injection on (SQLite workers: SIGUSR1 drops every open connection).
FAULTS = {
    "MPCTUNE_FAULT_INJECTION": "1",
    "MPCTUNE_WORKER_HEARTBEAT_S": "0.5",
    "MPCTUNE_WORKER_STALE_S": "4",
}
SMALL_TUNE = {"n_initial": 3, "iterations": 4, "n_restarts": 2, "seed": 11}


def _libpq(url: str) -> str:
    return url.replace("postgresql+psycopg://", "postgresql://", 1)


def drop_connections(database_url: str, workers: Workers) -> int:
    """Drop the workers' database connections; returns how many were dropped."""
    if database_url.startswith("sqlite"):
        live = [p for p in workers.procs.values() if p.poll() is None]
        for proc in live:
            os.kill(proc.pid, signal.SIGUSR1)
        return len(live)
    with psycopg.connect(_libpq(database_url), autocommit=True) as conn:
        row = conn.execute(
            "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity "
            "WHERE datname = current_database() AND pid <> pg_backend_pid()"
        ).fetchone()
    return int(row[0]) if row else 0


def _steady(call: Callable[[], T]) -> T:
    # The test's own pool is dropped too on PostgreSQL: its reads retry like the service's.
    return retry_transient(call, attempts=10)


def wait_done(
    store: Store,
    job_id: int,
    workers: Workers,
    *,
    timeout_s: float,
    during: Callable[[], None] | None = None,
    every_s: float = 1.0,
) -> JobRecord:
    """Poll until the job is finished, calling ``during`` every ``every_s`` meanwhile."""
    deadline = time.monotonic() + timeout_s
    next_fault = time.monotonic() + every_s
    job = _steady(lambda: store.jobs.get(job_id))
    while not is_finished(job):
        if time.monotonic() > deadline:
            pytest.fail(f"job {job_id} stuck: {job}\n{workers.logs()[-6000:]}")
        if during is not None and time.monotonic() >= next_fault:
            during()
            next_fault = time.monotonic() + every_s
        time.sleep(0.1)
        job = _steady(lambda: store.jobs.get(job_id))
    return job


def wait_listening(workers: Workers, count: int, timeout_s: float = 300.0) -> None:
    deadline = time.monotonic() + timeout_s
    while workers.logs().count("listening on") < count:
        if time.monotonic() > deadline:
            pytest.fail(f"workers did not start:\n{workers.logs()}")
        time.sleep(0.2)


def assert_nothing_open(store: Store) -> None:
    for status in (JobStatus.QUEUED, JobStatus.RUNNING):
        assert _steady(lambda s=status: store.jobs.list(status=s)) == []  # type: ignore[misc]


def test_drop_at_job_pickup(store: Store, workers: Workers, database_url: str) -> None:
    workers.start("w0", "--log-level", "info", env=FAULTS)
    wait_listening(workers, 1)
    drops = drop_connections(database_url, workers)  # stale pool when the job arrives
    job = submit_job(store, kind="generate", params={"n_closed_loop": 3, "n_synthetic": 0,
                                                      "seed": 2}, submitted_by=None)  # fmt: skip
    drops += drop_connections(database_url, workers)  # and again while it is picked up
    done = wait_done(store, job.id, workers, timeout_s=120)
    assert drops >= 2
    assert done.status is JobStatus.SUCCEEDED, done.error
    keys = sorted(t.key or "" for t in _steady(lambda: store.trajectories.list(job_id=job.id)))
    assert keys == [f"job{job.id}:closed_loop:{i}" for i in range(3)]  # each exactly once
    assert_nothing_open(store)


def test_drops_during_tune_tasks_and_at_completion(
    store: Store, workers: Workers, database_url: str, cost_model_id: int
) -> None:
    workers.start("w0", "--log-level", "info", env=FAULTS)
    workers.start("w1", "--log-level", "info", env=FAULTS)
    wait_listening(workers, 2)
    regions = [0, 5, 9]
    params = {"cost_model_id": cost_model_id, **SMALL_TUNE, "regions": regions}
    job = submit_job(store, kind="tune", params=params, submitted_by=None)
    counted = {"drops": 0}

    def drop() -> None:
        counted["drops"] += 1
        drop_connections(database_url, workers)

    # A drop every 0.5 s from pickup to the final write: tasks, progress, assembly, finish.
    done = wait_done(store, job.id, workers, timeout_s=300, during=drop, every_s=0.5)
    assert counted["drops"] >= 5, "the job finished too fast to be tested: raise the budget"
    assert done.status is JobStatus.SUCCEEDED, f"{done.error}\n{workers.logs()[-6000:]}"
    keys = [(r.region, r.restart) for r in _steady(lambda: store.region_results.list(job.id))]
    assert sorted(keys) == [(r, k) for r in regions for k in range(2)]  # each once
    sets = [c for c in _steady(store.controller_sets.list) if c.job_id == job.id]
    assert len(sets) == 1 and done.result == {"controller_set_id": sets[0].id, "regions": 3}
    assert_nothing_open(store)


def test_a_recorded_job_whose_enqueue_was_lost_still_runs(store: Store, workers: Workers) -> None:
    # What an API that died between recording the job and enqueueing it leaves behind.
    job = store.jobs.create("generate", {"n_closed_loop": 2, "n_synthetic": 0, "seed": 4}, None)
    workers.start("w0", env={**FAULTS, "MPCTUNE_FAULT_INJECTION": ""})
    done = wait_done(store, job.id, workers, timeout_s=120)
    assert done.status is JobStatus.SUCCEEDED, done.error
    assert done.workflow_id == workflow_id_for(job.id)
    assert_nothing_open(store)


def _readme_worker(database_url: str, log: Path) -> subprocess.Popen[bytes]:
    """``mpctune worker`` with no options, as the README's scale-out recipe runs it."""
    env = dict(os.environ, MPCTUNE_DATABASE_URL=database_url)
    env.update({k: v for k, v in FAULTS.items() if k != "MPCTUNE_FAULT_INJECTION"})
    env.pop("MPCTUNE_DBOS_SYSTEM_DATABASE_URL", None)
    return subprocess.Popen(
        [sys.executable, "-m", "mpctune.cli", "worker", "--log-level", "info"],
        env=env,
        stdout=log.open("wb"),
        stderr=subprocess.STDOUT,
    )


def test_kill_9_of_one_of_two_readme_workers_is_taken_over(
    store: Store, database_url: str, cost_model_id: int, tmp_path: Path
) -> None:
    logs = [tmp_path / "a.log", tmp_path / "b.log"]
    procs = [_readme_worker(database_url, log) for log in logs]
    try:
        deadline = time.monotonic() + 300  # a cold start under load takes minutes
        while len(store.workers.list()) < 2 or not all(
            "listening on" in p.read_text(errors="replace") for p in logs
        ):
            assert time.monotonic() < deadline, "\n".join(p.read_text() for p in logs)
            time.sleep(0.2)
        ids = {w.executor_id: w.pid for w in store.workers.list()}
        assert len(ids) == 2  # two executor ids on one host: the default is unique
        regions = [1, 4, 7, 10]
        params = {"cost_model_id": cost_model_id, **SMALL_TUNE, "regions": regions}
        job = submit_job(store, kind="tune", params=params, submitted_by=None)
        client = job_queue_client(system_database_url(database_url))
        deadline = time.monotonic() + 90
        state = client.workflow(workflow_id_for(job.id))
        while state is None or state.executor_id not in ids or state.status != "PENDING":
            assert time.monotonic() < deadline, f"job not picked up: {state}"
            time.sleep(0.1)
            state = client.workflow(workflow_id_for(job.id))
        # Kill the worker running the job's orchestration: only a takeover can finish it.
        victim = next(p for p in procs if p.pid == ids[str(state.executor_id)])
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=10)
        survivor = next(p for p in procs if p is not victim)
        deadline = time.monotonic() + 240
        done = store.jobs.get(job.id)
        while not is_finished(done):
            assert time.monotonic() < deadline, "\n".join(p.read_text() for p in logs)
            time.sleep(0.3)
            done = store.jobs.get(job.id)
        assert done.status is JobStatus.SUCCEEDED, done.error
        assert survivor.poll() is None
        keys = sorted((r.region, r.restart) for r in store.region_results.list(job.id))
        assert keys == [(r, k) for r in regions for k in range(2)]
        assert [w.executor_id for w in store.workers.list()] == [
            e for e in ids if e != state.executor_id
        ]  # the dead one was claimed and removed
        assert_nothing_open(store)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=30)


def _children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (from /proc: field 4 of stat is the parent)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if stat.read_text().rsplit(")", 1)[1].split()[1] == str(pid):
                found.append(int(stat.parent.name))
        except (OSError, IndexError):
            continue
    return found


def test_kill_9_of_the_whole_service_resumes_the_job_once(
    store: Store, database_url: str, cost_model_id: int, tmp_path: Path
) -> None:
    from mpctune.demo.server import LocalService

    workspace = tmp_path / "service"
    workspace.mkdir()
    regions = [2, 5, 8, 11]
    # Long enough tasks (8 of them on 2 workers) that the kill lands with work left to do.
    budget = {**SMALL_TUNE, "iterations": 40}
    params = {"cost_model_id": cost_model_id, **budget, "regions": regions}
    env = {k: v for k, v in FAULTS.items() if k != "MPCTUNE_FAULT_INJECTION"}
    with LocalService(workspace, workers=2, database_url=database_url, env=env) as service:
        job = submit_job(store, kind="tune", params=params, submitted_by=None)
        deadline = time.monotonic() + 300
        while not store.region_results.list(job.id):
            assert time.monotonic() < deadline, service.log.read_text()[-4000:]
            time.sleep(0.2)
        workers = _children(service.pid)
        assert len(workers) == 2, workers
        os.kill(service.pid, signal.SIGKILL)  # the API and, with it, its workers
        deadline = time.monotonic() + 30
        while any(Path(f"/proc/{pid}").exists() for pid in workers):
            assert time.monotonic() < deadline, "workers outlived the killed service"
            time.sleep(0.2)
    before = {(r.region, r.restart): r.id for r in store.region_results.list(job.id)}
    assert store.jobs.get(job.id).status is JobStatus.RUNNING
    assert len(before) < len(regions) * 2  # work was left: only a resume can finish it
    with LocalService(workspace, workers=2, database_url=database_url, env=env):
        done = wait_done(store, job.id, Workers(database_url, tmp_path), timeout_s=300)
    assert done.status is JobStatus.SUCCEEDED, done.error
    results = store.region_results.list(job.id)
    assert sorted((r.region, r.restart) for r in results) == [
        (r, k) for r in regions for k in range(2)
    ]
    kept = {(r.region, r.restart): r.id for r in results}
    assert all(kept[k] == i for k, i in before.items())  # finished work was not redone
    assert_nothing_open(store)
