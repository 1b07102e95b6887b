"""The scale-out topology of docker-compose.yml, without containers.

One API process (``mpctune serve --no-worker``) and two ``mpctune worker`` processes on one
PostgreSQL database share a single tuning job: its (region, restart) tasks are spread over
both workers through the database's queues, and every region's result is stored once.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import psycopg
import pytest

from mpctune.demo.server import LocalService
from mpctune.store import open_store

pytestmark = pytest.mark.slow

TIMEOUT_S = 300.0


def _start_worker(database_url: str, executor_id: str, log: Path) -> subprocess.Popen[bytes]:
    env = dict(os.environ, MPCTUNE_DATABASE_URL=database_url)
    env.pop("MPCTUNE_DBOS_SYSTEM_DATABASE_URL", None)
    argv = [sys.executable, "-m", "mpctune.cli", "worker", "--executor-id", executor_id]
    return subprocess.Popen(
        [*argv, "--log-level", "info"], env=env, stdout=log.open("wb"), stderr=subprocess.STDOUT
    )


def _wait_listening(logs: list[Path]) -> None:
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        if all("listening on" in p.read_text(errors="replace") for p in logs):
            return
        time.sleep(0.3)
    pytest.fail("workers did not start:\n" + "\n".join(p.read_text() for p in logs))


def test_api_and_two_workers_share_one_tuning_job(
    postgres_url: str, tmp_path: Path, cost_model_artifact: tuple[bytes, dict[str, object]]
) -> None:
    store = open_store(postgres_url)
    artifact, metrics = cost_model_artifact
    model = store.cost_models.add(
        "scale-out", artifact, metrics=metrics, feature_set="extended",
        provenance={"source": "tests/jobs/test_scale_out"}, n_labels=40,
    )  # fmt: skip
    _, token = store.users.create("engineer-1", "engineer")
    logs = [tmp_path / "worker-a.log", tmp_path / "worker-b.log"]
    procs = [
        _start_worker(postgres_url, "scale-a", logs[0]),
        _start_worker(postgres_url, "scale-b", logs[1]),
    ]
    try:
        _wait_listening(logs)
        with LocalService(tmp_path / "api", workers=0, database_url=postgres_url) as api:
            http = httpx.Client(
                base_url=f"{api.base_url}/api/v1",
                headers={"Authorization": f"Bearer {token}"},
                timeout=30.0,
            )
            params = {"cost_model_id": model.id, "n_initial": 4, "iterations": 4,
                      "n_restarts": 2, "seed": 3}  # fmt: skip
            r = http.post("/jobs", json={"kind": "tune", "params": params})
            assert r.status_code == 202, r.text
            job = r.json()
            deadline = time.monotonic() + TIMEOUT_S
            while job["status"] in ("queued", "running"):
                assert time.monotonic() < deadline, f"tune job stuck: {job}"
                time.sleep(0.5)
                job = http.get(f"/jobs/{job['id']}").json()
            assert job["status"] == "succeeded", job["error"]
            controller = http.get(f"/controllers/{job['result']['controller_set_id']}").json()
            http.close()
    finally:
        for proc in procs:
            proc.kill()
            proc.wait(timeout=30)
    assert sorted(e["region"] for e in controller["regions"]) == list(range(12))
    results = store.region_results.list(job["id"])
    keys = [(r.region, r.restart) for r in results]
    assert len(keys) == len(set(keys)) == 24  # 12 regions × 2 restarts, each stored once
    # Which worker ran each task: DBOS records the executor of every workflow it dequeued.
    dsn = postgres_url.replace("postgresql+psycopg://", "postgresql://", 1)
    with psycopg.connect(dsn) as conn:
        rows = conn.execute(
            "SELECT executor_id, count(*) FROM dbos.workflow_status "
            "WHERE queue_name = 'mpctune_tasks' GROUP BY executor_id"
        ).fetchall()
    by_worker = dict(rows)
    assert set(by_worker) == {"scale-a", "scale-b"}, by_worker
    assert sum(by_worker.values()) >= 24
    store.close()
