"""GET /job-kinds: the params schema of each job kind, what the browser's job form is built from."""

from __future__ import annotations

from typing import Any

from mpctune.jobs.params import params_schemas


def test_job_kinds_serves_the_params_schemas(api: Any) -> None:
    got = api.client.get("/api/v1/job-kinds", headers=api.auth("calibrator"))
    assert got.status_code == 200, got.text
    assert got.json() == params_schemas()
    assert got.json()["tune"]["properties"]["n_restarts"]["title"] == "restarts per region"


def test_job_kinds_needs_a_token(api: Any) -> None:
    assert api.client.get("/api/v1/job-kinds").status_code == 401
