"""Jobs over HTTP: submit (202), list, get, cancel (202, then 409), validation, roles.

Only the API side: the job is recorded and enqueued in the DBOS system database; no worker
runs here (the jobs package's tests run workers).
"""

from __future__ import annotations

from typing import Any

import pytest


def test_submit_list_get_cancel(api: Any) -> None:
    headers = api.auth("engineer")
    submitted = api.client.post(
        "/api/v1/jobs", json={"kind": "generate", "params": {"seed": 3}}, headers=headers
    )
    assert submitted.status_code == 202, submitted.text
    job = submitted.json()
    assert job["status"] == "queued" and job["kind"] == "generate"
    assert job["params"]["seed"] == 3 and job["params"]["n_synthetic"] == 20  # defaults filled
    assert job["submitted_by"] == api.user_ids["engineer"]
    listed = api.client.get("/api/v1/jobs", headers=api.auth("calibrator")).json()
    assert [j["id"] for j in listed] == [job["id"]]
    filtered = api.client.get(
        "/api/v1/jobs", params={"status": "running"}, headers=api.auth("calibrator")
    ).json()
    assert filtered == []
    got = api.client.get(f"/api/v1/jobs/{job['id']}", headers=api.auth("calibrator")).json()
    assert got["id"] == job["id"] and got["progress"] == 0.0
    cancelled = api.client.post(f"/api/v1/jobs/{job['id']}/cancel", headers=headers)
    assert cancelled.status_code == 202 and cancelled.json()["status"] == "cancelled"
    again = api.client.post(f"/api/v1/jobs/{job['id']}/cancel", headers=headers)
    assert again.status_code == 409 and again.json()["error"] == "conflict"


def test_invalid_job_params_name_the_field(api: Any) -> None:
    headers = api.auth("engineer")
    bad = api.client.post(
        "/api/v1/jobs",
        json={"kind": "generate", "params": {"n_closed_loop": -1}},
        headers=headers,
    )
    assert bad.status_code == 422 and "n_closed_loop" in bad.json()["detail"]
    unknown = api.client.post("/api/v1/jobs", json={"kind": "bake"}, headers=headers)
    assert unknown.status_code == 422 and unknown.json()["fields"][0]["field"] == "kind"
    assert api.store.jobs.list() == []


def test_calibrators_cannot_submit(api: Any) -> None:
    denied = api.client.post(
        "/api/v1/jobs", json={"kind": "train", "params": {}}, headers=api.auth("calibrator")
    )
    assert denied.status_code == 403
    assert api.store.jobs.list() == []


def test_workers_are_listed_with_liveness(api: Any) -> None:
    from datetime import timedelta

    from sqlalchemy import update

    from mpctune.store.models import Worker, utcnow

    assert api.client.get("/api/v1/workers", headers=api.auth("engineer")).json() == []
    api.store.workers.beat("host-w0", hostname="host", pid=4242)
    api.store.workers.beat("host-w1", hostname="host", pid=4243)
    with api.store.session() as s:  # w1 last heard of 10 minutes ago
        s.execute(
            update(Worker)
            .where(Worker.executor_id == "host-w1")
            .values(last_seen=utcnow() - timedelta(minutes=10))
        )
    listed = api.client.get("/api/v1/workers", headers=api.auth("engineer"))
    assert listed.status_code == 200
    assert [(w["executor_id"], w["alive"], w["pid"]) for w in listed.json()] == [
        ("host-w0", True, 4242),
        ("host-w1", False, 4243),
    ]
    assert api.client.get("/api/v1/workers", headers=api.auth("calibrator")).status_code == 403


def test_a_retry_with_the_same_client_key_returns_the_same_job(api: Any) -> None:
    headers = api.auth("engineer")
    body = {"kind": "generate", "params": {"n_closed_loop": 2}, "client_key": "submit-1"}
    first = api.client.post("/api/v1/jobs", json=body, headers=headers)
    again = api.client.post("/api/v1/jobs", json=body, headers=headers)
    assert first.status_code == again.status_code == 202
    assert first.json()["id"] == again.json()["id"] and again.json()["client_key"] == "submit-1"
    assert len(api.store.jobs.list()) == 1
    other = api.client.post(
        "/api/v1/jobs", json={**body, "params": {"n_closed_loop": 3}}, headers=headers
    )
    assert other.status_code == 409 and "client_key" in other.json()["detail"]


def test_engineers_cancel_their_own_jobs_admins_any(api: Any) -> None:
    from mpctune.store import JobStatus

    mine = api.store.users.create("engineer-2", "engineer")
    other_headers = {"Authorization": f"Bearer {mine[1]}"}
    body = {"kind": "generate", "params": {"n_closed_loop": 2}}
    job = api.client.post("/api/v1/jobs", json=body, headers=api.auth("engineer")).json()
    denied = api.client.post(f"/api/v1/jobs/{job['id']}/cancel", headers=other_headers)
    assert denied.status_code == 403 and "another user" in denied.json()["detail"]
    assert api.store.jobs.get(job["id"]).status is JobStatus.QUEUED
    done = api.client.post(f"/api/v1/jobs/{job['id']}/cancel", headers=api.auth("admin"))
    assert done.status_code == 202
    assert done.json()["cancelled_by"] == api.user_ids["admin"]
    assert done.json()["status"] == "cancelled"


def test_jobs_that_cannot_run_are_refused_naming_the_problem(api: Any) -> None:
    headers = api.auth("engineer")
    train = api.client.post("/api/v1/jobs", json={"kind": "train", "params": {}}, headers=headers)
    assert train.status_code == 409 and "at least 10 labels" in train.json()["detail"]
    tune = api.client.post("/api/v1/jobs", json={"kind": "tune", "params": {}}, headers=headers)
    assert tune.status_code == 409 and "needs a cost model" in tune.json()["detail"]
    for bad in (2**31, 10**30):
        out = api.client.post(
            "/api/v1/jobs",
            json={"kind": "validate", "params": {"controller_set_id": bad}},
            headers=headers,
        )
        assert out.status_code == 422 and "controller_set_id" in out.json()["detail"]
    assert api.store.jobs.list() == []


def test_open_job_quota_is_a_429_naming_the_limit(
    api: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MPCTUNE_QUOTA_OPEN_PER_USER", "2")
    headers = api.auth("engineer")
    body = {"kind": "generate", "params": {"n_closed_loop": 2}}
    codes = [api.client.post("/api/v1/jobs", json=body, headers=headers) for _ in range(3)]
    assert [c.status_code for c in codes] == [202, 202, 429]
    assert codes[2].json()["error"] == "quota_exceeded"
    assert "limit per user is 2" in codes[2].json()["detail"]
