"""The whole product through HTTP with small budgets: generate → label → train → tune →
controller, with a real worker process on each database."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

JOB_TIMEOUT_S = 420.0


@pytest.fixture
def worker(api: Any, store_url: str, tmp_path: Path) -> Iterator[subprocess.Popen[bytes]]:
    """One job worker (``python -m mpctune.jobs``) on the test's database."""
    env = dict(os.environ, MPCTUNE_DATABASE_URL=store_url)
    env.pop("MPCTUNE_DBOS_SYSTEM_DATABASE_URL", None)
    log = (tmp_path / "worker.log").open("wb")
    proc = subprocess.Popen(
        [sys.executable, "-m", "mpctune.jobs", "--executor-id", f"api-flow-{os.getpid()}"],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    yield proc
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _run_job(api: Any, kind: str, params: dict[str, Any], log: Path) -> dict[str, Any]:
    submitted = api.client.post(
        "/api/v1/jobs", json={"kind": kind, "params": params}, headers=api.auth("engineer")
    )
    assert submitted.status_code == 202, submitted.text
    job_id = submitted.json()["id"]
    deadline = time.monotonic() + JOB_TIMEOUT_S
    while True:
        job = api.client.get(f"/api/v1/jobs/{job_id}", headers=api.auth("calibrator")).json()
        if job["status"] in ("succeeded", "failed", "cancelled"):
            break
        if time.monotonic() > deadline:
            pytest.fail(f"{kind} job stuck: {job}\n{log.read_text(errors='replace')[-3000:]}")
        time.sleep(0.5)
    assert job["status"] == "succeeded", f"{job}\n{log.read_text(errors='replace')[-3000:]}"
    assert job["progress"] == 1.0
    result: dict[str, Any] = job["result"]
    return result


def _grade_until(api: Any, n: int) -> int:
    """Grade ``n`` items as the calibrator, worse for bigger overshoot (feature 1)."""
    headers = api.auth("calibrator")
    for i in range(n):
        item = api.client.get("/api/v1/labelling/next", headers=headers)
        assert item.status_code == 200, f"ran out of items after {i}"
        body = item.json()
        grade = max(0.0, min(10.0, 9.0 - 0.2 * body["features"]["values"][1]))
        posted = api.client.post(
            "/api/v1/labels",
            json={"trajectory_id": body["trajectory_id"], "grade": round(grade, 2),
                  "client_key": f"flow-{i}", "time_taken_ms": 1500},
            headers=headers,
        )  # fmt: skip
        assert posted.status_code == 201
    return n


@pytest.mark.slow
def test_label_train_tune_controller_flow(api: Any, worker: Any, tmp_path: Path) -> None:
    log = tmp_path / "worker.log"
    generated = _run_job(
        api, "generate", {"n_closed_loop": 2, "n_synthetic": 16, "regions": [0], "seed": 0}, log
    )
    assert generated["trajectories"] >= 16
    _grade_until(api, 14)
    trained = _run_job(api, "train", {"cost_model_name": "flow", "ensemble": 2, "seed": 0}, log)
    model_id = trained["cost_model_id"]
    model = api.client.get(f"/api/v1/cost-models/{model_id}", headers=api.auth("engineer"))
    assert model.status_code == 200 and len(model.json()["predictions"]["given"]) >= 14
    tuned = _run_job(
        api,
        "tune",
        {"cost_model_id": model_id, "regions": [0], "n_initial": 2, "iterations": 2,
         "seed": 0},
        log,
    )  # fmt: skip
    cid = tuned["controller_set_id"]
    headers = api.auth("calibrator")
    controller = api.client.get(f"/api/v1/controllers/{cid}", headers=headers).json()
    assert [r["region"] for r in controller["regions"]] == [0]
    assert controller["provenance"]["cost_model_id"] == model_id
    assert api.client.get(f"/api/v1/controllers/{cid}.mat", headers=headers).status_code == 200
    responses = api.client.get(
        f"/api/v1/controllers/{cid}/responses", params={"region": 0}, headers=headers
    )
    assert responses.status_code == 200 and len(responses.json()["t"]) > 10
