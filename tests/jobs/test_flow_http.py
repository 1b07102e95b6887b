"""The whole flow through HTTP against a live ``mpctune serve`` with a real worker process.

generate → a simulated calibrator grades through ``/labelling/next`` and ``POST /labels`` →
train → tune → the controller set, its step responses; and a job cancelled through HTTP.
Small budgets; SQLite and PostgreSQL.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from mpctune.demo.server import LocalService
from mpctune.store import Store

pytestmark = pytest.mark.slow

N_LABELS = 16
JOB_TIMEOUT_S = 150.0


class Service(LocalService):
    """``mpctune serve --workers 1`` on a free loopback port, with tokens per role."""

    def __init__(self, database_url: str, workspace: Path, tokens: dict[str, str]) -> None:
        super().__init__(workspace, workers=1, database_url=database_url)
        self.base = f"{self.base_url}/api/v1"
        self.tokens = tokens

    def client(self, role: str) -> httpx.Client:
        headers = {"Authorization": f"Bearer {self.tokens[role]}"}
        return httpx.Client(base_url=self.base, headers=headers, timeout=30.0)


@pytest.fixture
def service(store: Store, database_url: str, tmp_path: Path) -> Iterator[Service]:
    tokens = {}
    for role in ("calibrator", "engineer"):
        _, tokens[role] = store.users.create(f"{role}-1", role)
    with Service(database_url, tmp_path / "service", tokens) as svc:
        yield svc


def _run_job(svc: Service, kind: str, params: dict[str, Any]) -> dict[str, Any]:
    """Submit through HTTP and poll ``GET /jobs/{id}`` until it has finished."""
    with svc.client("engineer") as http:
        r = http.post("/jobs", json={"kind": kind, "params": params})
        assert r.status_code == 202, r.text
        job = r.json()
        assert job["status"] == "queued"
        deadline = time.monotonic() + JOB_TIMEOUT_S
        seen = {job["status"]}
        while job["status"] in ("queued", "running"):
            if time.monotonic() > deadline:
                pytest.fail(f"{kind} job stuck: {job}\n{svc.log.read_text()}")
            time.sleep(0.3)
            job = http.get(f"/jobs/{job['id']}").json()
            seen.add(job["status"])
            assert 0.0 <= job["progress"] <= 1.0
    assert job["status"] == "succeeded", job["error"]
    assert job["progress"] == 1.0 and job["finished_at"] is not None
    return job


def _grade_items(svc: Service, n: int) -> int:
    """A simulated calibrator grades ``n`` items served by active learning."""
    from mpctune.expert import CALIBRATORS

    calibrator = CALIBRATORS["balanced"]
    rng = np.random.default_rng(1)
    stored = 0
    with svc.client("calibrator") as http:
        for i in range(n):
            r = http.get("/labelling/next")
            if r.status_code == 204:
                break
            assert r.status_code == 200, r.text
            item = r.json()
            assert len(item["series"]["t"]) == len(item["series"]["y1"])
            grade = float(calibrator.grade(np.array([item["features"]["values"]]), rng)[0])
            body = {"trajectory_id": item["trajectory_id"], "grade": round(grade, 1),
                    "client_key": f"flow-{i}", "time_taken_ms": 900}  # fmt: skip
            r = http.post("/labels", json=body)
            assert r.status_code == 201, r.text
            stored += 1
            assert http.post("/labels", json=body).status_code == 200  # idempotent retry
    return stored


def _tune_and_inspect(svc: Service, cost_model_id: int) -> None:
    params = {"cost_model_id": cost_model_id, "regions": [2, 7], "n_initial": 3,
              "iterations": 3, "seed": 1}  # fmt: skip
    tuned = _run_job(svc, "tune", params)
    controller_id = tuned["result"]["controller_set_id"]
    with svc.client("calibrator") as http:
        controller = http.get(f"/controllers/{controller_id}").json()
        responses = http.get(f"/controllers/{controller_id}/responses", params={"region": 7})
        assert http.get(f"/controllers/{controller_id}/cycle").status_code == 404
    assert [r["region"] for r in controller["regions"]] == [2, 7]
    assert controller["provenance"]["cost_model_id"] == cost_model_id
    for entry in controller["regions"]:
        assert np.all(np.linalg.eigvalsh(np.array(entry["R"])) > 0)  # R ≻ 0
        # include_default keeps the default tuning a candidate: never worse under Ĉ_h.
        assert entry["score_tuned"] <= entry["score_default"] + 1e-9
    assert responses.status_code == 200
    body = responses.json()
    assert len(body["t"]) == len(body["tuned"]["y1"]) == len(body["default"]["y2"]) == 251

    validated = _run_job(svc, "validate", {"controller_set_id": controller_id})
    assert validated["result"]["controller_set_id"] == controller_id
    with svc.client("calibrator") as http:
        cycle = http.get(f"/controllers/{controller_id}/cycle").json()
    assert len(cycle["t"]) == len(cycle["boost"]) == len(cycle["egr_ref"]) <= 4001
    assert cycle["t"][-1] == pytest.approx(400.0, abs=0.1)  # the EUDC lasts 400 s
    assert 0.0 < cycle["tracking"]["boost_rms_kpa"] <= cycle["tracking"]["boost_max_kpa"]


def _cancel_running_tune(svc: Service, cost_model_id: int) -> None:
    """Cancel a long tuning job once it runs; the single worker must then be free again."""
    params = {"cost_model_id": cost_model_id, "n_initial": 20, "iterations": 400}
    with svc.client("engineer") as http:
        n_controllers = len(http.get("/controllers").json())
        job = http.post("/jobs", json={"kind": "tune", "params": params}).json()
        deadline = time.monotonic() + JOB_TIMEOUT_S
        while http.get(f"/jobs/{job['id']}").json()["status"] != "running":
            assert time.monotonic() < deadline, svc.log.read_text()
            time.sleep(0.2)
        time.sleep(1.0)  # let its first tasks start
        r = http.post(f"/jobs/{job['id']}/cancel")
        assert r.status_code == 202, r.text
        assert r.json()["status"] == "cancelled"
        assert http.post(f"/jobs/{job['id']}/cancel").status_code == 409
        time.sleep(2.0)
        final = http.get(f"/jobs/{job['id']}").json()
        assert final["status"] == "cancelled" and final["result"] is None
        assert len(http.get("/controllers").json()) == n_controllers
    # Had a cancelled task kept running (12 regions × 400 iterations: minutes), it would
    # hold the worker's only task slot and this small job would time out.
    done = _run_job(svc, "generate", {"n_closed_loop": 2, "n_synthetic": 1})
    assert done["result"]["trajectories"] == 3


def _unrunnable_jobs_are_refused_at_submit(svc: Service) -> None:
    """A job that could only fail in a worker is refused with a 4xx naming the problem."""
    with svc.client("engineer") as http:
        n_jobs = len(http.get("/jobs").json())
        bad = http.post("/jobs", json={"kind": "tune", "params": {"iterations": -1}})
        assert bad.status_code == 422 and "iterations" in bad.text
        validate = {"kind": "validate", "params": {"controller_set_id": 999}}
        missing = http.post("/jobs", json=validate)
        assert missing.status_code == 422
        assert missing.json()["detail"] == "params.controller_set_id: controller set 999 not found"
        huge = http.post("/jobs", json={"kind": "tune", "params": {"cost_model_id": 2**31}})
        assert huge.status_code == 422 and "cost_model_id" in huge.text
        big = {"n_initial": 500, "iterations": 2000, "n_restarts": 16}
        too_big = http.post("/jobs", json={"kind": "tune", "params": big})
        assert too_big.status_code == 422 and "closed-loop evaluations" in too_big.text
        assert len(http.get("/jobs").json()) == n_jobs  # none of them was queued


def test_label_train_tune_controller_over_http(service: Service) -> None:
    generated = _run_job(service, "generate", {"n_closed_loop": 14, "n_synthetic": 8, "seed": 3})
    assert generated["result"]["trajectories"] == 22

    assert _grade_items(service, N_LABELS) == N_LABELS

    trained = _run_job(service, "train", {"cost_model_name": "flow", "ensemble": 2, "seed": 0})
    cost_model_id = trained["result"]["cost_model_id"]
    with service.client("engineer") as http:
        model = http.get(f"/cost-models/{cost_model_id}").json()
    assert model["name"] == "flow" and model["n_labels"] == N_LABELS

    _tune_and_inspect(service, cost_model_id)
    _unrunnable_jobs_are_refused_at_submit(service)
    _cancel_running_tune(service, cost_model_id)
