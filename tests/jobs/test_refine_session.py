"""Refinement sessions on a (simulated) test bench: proposals, uploads, the whole loop.

Without a worker: the session's proposals (run in-process, as the task would) stay in the
trust region and are safe on the twin; uploads are idempotent, and a malformed or mismatched
one gets a clear 4xx and changes nothing; the Grade and Compare pages serve bench runs.
With workers (SQLite; the job engine's PostgreSQL path is the fault suite's): a session
runs to a refined controller set with ``mpctune bench-client`` as a separate process and a
calibrator grading through HTTP, across a kill -9 of its worker.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from mpctune.errors import ConflictError, InvalidInputError
from mpctune.jobs.controllers import region_entry
from mpctune.jobs.refine import parse_params, refine_status, session_runs, submit_refinement
from mpctune.jobs.refine_propose import propose_task
from mpctune.mpc import Weights
from mpctune.store import JobStatus, Store
from mpctune.store.bench_runs import bench_runs, load_state
from mpctune.tuning.knobs import TrustRegion

from .conftest import is_finished, wait_for

REGION = 5
#: Small enough for CI: few candidates per proposal, three runs per region.
SMALL = {"runs_per_region": 3, "n_candidates": 8, "trust_factor": 2.0, "seed": 1}


def _offline_set(store: Store, cost_model_id: int | None, regions: tuple[int, ...]) -> int:
    from mpctune.plant import default_regions

    entries = [
        region_entry(
            r, default_regions()[r].theta, Weights.default(), score_default=None, score_tuned=None
        )
        for r in regions
    ]
    record = store.controller_sets.add(
        regions=entries, provenance={"source": "tests"}, cost_model_id=cost_model_id
    )
    return record.id


def _session(
    store: Store, cost_model_id: int, regions: tuple[int, ...] = (REGION,), **extra: Any
) -> int:
    """A session's job row (not enqueued: the tests run its task in-process)."""
    set_id = _offline_set(store, cost_model_id, regions)
    given = {"controller_set_id": set_id, **SMALL, **extra}
    params = parse_params(given).model_dump(mode="json")
    job, _ = store.jobs.create_once("refine", params, None, client_key=f"t{set_id}")
    return job.id


def _propose(store: Store, job_id: int, iteration: int) -> dict[str, Any]:
    params = store.jobs.get(job_id).params
    return propose_task(
        store, job_id, {"iteration": iteration, "params": params}, lambda f, m: None
    )


def _bench_body(request: dict[str, Any], seed: int = 0) -> dict[str, Any]:
    from mpctune.refine.benchsim import BenchPlant

    return BenchPlant(seed=3).simulate(request, run_seed=seed).upload_body()


def _answer_runs(store: Store, job_id: int, user_id: int, outcome: str) -> None:
    """Compare every uploaded candidate run with its incumbent's run (``outcome``: a, b, tie;
    a = the candidate), once."""
    state = load_state(store, job_id)
    assert state is not None
    tid = {u.run_id: u.trajectory_id for u in bench_runs(store, job_id)}
    for run in state["runs"]:
        rid, other = int(run["id"]), run.get("against")
        if other is None or rid not in tid:
            continue
        store.comparisons.add(
            user_id=user_id,
            a_id=tid[rid],
            b_id=tid[int(other)],
            outcome=outcome,
            client_key=f"c{rid}",
        )


# ---------------------------------------------------------------- no worker needed


def test_params_and_references_are_checked(store: Store, cost_model_id: int) -> None:
    with pytest.raises(InvalidInputError, match=r"params\.controller_set_id"):
        parse_params({})
    with pytest.raises(InvalidInputError, match=r"params\.trust_factor"):
        parse_params({"controller_set_id": 1, "trust_factor": 1.0})
    with pytest.raises(InvalidInputError, match=r"params\.twin"):
        parse_params({"controller_set_id": 1, "twin": "engine"})
    with pytest.raises(InvalidInputError, match="controller set 99 not found"):
        submit_refinement(store, params={"controller_set_id": 99}, submitted_by=None)
    no_model = _offline_set(store, None, (REGION,))
    with pytest.raises(ConflictError, match="cost model"):
        submit_refinement(store, params={"controller_set_id": no_model}, submitted_by=None)
    partial = _offline_set(store, cost_model_id, (REGION,))
    with pytest.raises(InvalidInputError, match=r"no regions \[3\]"):
        submit_refinement(
            store, params={"controller_set_id": partial, "regions": [3]}, submitted_by=None
        )


@pytest.mark.parametrize("tie_to_twin", [False, True])
def test_proposals_stay_in_the_trust_region_and_are_safe_on_the_twin(
    store: Store, cost_model_id: int, tie_to_twin: bool
) -> None:
    from mpctune.costmodel import CostModel
    from mpctune.jobs.refine import receive_result
    from mpctune.plant import default_regions
    from mpctune.sim import step_response

    job_id = _session(store, cost_model_id, tie_to_twin=tie_to_twin)
    user, _ = store.users.create("cal", "calibrator")
    first = _propose(store, job_id, 1)
    assert first == {"stop": False, "runs": 1}
    assert _propose(store, job_id, 1) == first  # a re-run records nothing twice
    [run] = session_runs(store, job_id, "requested")
    assert run["purpose"] == "incumbent" and run["knobs"] == [0.0] * 8
    model = CostModel.from_bytes(store.cost_models.get(cost_model_id).artifact)
    trust = TrustRegion(SMALL["trust_factor"])
    for it in (2, 3):
        [run] = session_runs(store, job_id, "requested")
        body = json.dumps(_bench_body(run, it)).encode()
        receive_result(
            store,
            job_id=job_id,
            run_id=run["id"],
            content_type="application/json",
            body=body,
            uploaded_by=None,
        )
        _answer_runs(store, job_id, user.id, "tie")
        out = _propose(store, job_id, it)
        assert out["stop"] is False
    state = load_state(store, job_id)
    assert state is not None
    runs = state["runs"]
    assert [r["attempt"] for r in runs] == [1, 2, 3]
    incumbent = runs[0]
    for r in runs[1:]:
        assert trust.contains(r["knobs"]), r["knobs"]
        assert r["against"] == incumbent["id"]  # compared with the incumbent's own run
        incumbent_grade = incumbent["twin_grade"]
        # the twin, re-run at the proposed weights: no failure, no chatter, not much worse
        resp = step_response(
            default_regions()[REGION],
            Weights.from_dict(r["weights"]),
            plant="wahlstrom",
        )
        failure = resp.features.failure
        assert failure is None or not (failure.unacceptable or any(failure.chattering))
        assert 10.0 - float(model.badness(resp.features)[0]) >= incumbent_grade - 0.5
        # every answer is a tie: the incumbent changes only when ties go to the twin and
        # the twin predicts the candidate better
        if tie_to_twin and r["twin_grade"] > incumbent_grade:
            incumbent = r
    # the run budget (3) is used: the next iteration closes the region and stores the set
    [run] = session_runs(store, job_id, "requested")
    receive_result(
        store,
        job_id=job_id,
        run_id=run["id"],
        content_type="application/json",
        body=json.dumps(_bench_body(run, 9)).encode(),
        uploaded_by=None,
    )
    _answer_runs(store, job_id, user.id, "tie")
    done = _propose(store, job_id, 4)
    assert done["stop"] is True and done["runs"] == 3
    refined = store.controller_sets.get(int(done["controller_set_id"]))
    assert refined.provenance["refinement_job_id"] == job_id
    assert [r["attempt"] for r in refined.provenance["runs"]] == [1, 2, 3]
    # the delivered controller is the incumbent the evidence rule leaves
    assert refined.provenance["incumbents"][str(REGION)] == incumbent["id"]
    expected = Weights.from_dict(incumbent["weights"])
    np.testing.assert_allclose(refined.regions[0]["R"], expected.R)
    if not tie_to_twin:  # ties are no evidence: the offline controller stays
        np.testing.assert_allclose(refined.regions[0]["R"], np.eye(3))
    else:  # the candidates were proposed for their predicted gain: a tie takes one
        assert incumbent["id"] != runs[0]["id"]


@pytest.fixture
def client(store: Store) -> Iterator[tuple[TestClient, dict[str, str]]]:
    from mpctune.api import create_app
    from mpctune.settings import Settings

    settings = Settings(database_url=str(store.database.engine.url), frontend_dir=Path("none"))
    _, token = store.users.create("bench", "engineer")
    with TestClient(create_app(store=store, settings=settings)) as c:
        yield c, {"Authorization": f"Bearer {token}"}


def test_uploads_are_idempotent_and_bad_ones_change_nothing(
    store: Store, cost_model_id: int, client: tuple[TestClient, dict[str, str]]
) -> None:
    c, auth = client
    job_id = _session(store, cost_model_id, evidence="both")  # the Grade page asks too
    _propose(store, job_id, 1)
    runs = c.get(f"/api/v1/refinements/{job_id}/runs?status=requested", headers=auth)
    assert runs.status_code == 200, runs.text
    [run] = runs.json()
    assert run["controller"]["horizon"] == 20 and run["scenario"]["kind"] == "step"
    body = _bench_body(run)
    url = f"/api/v1/refinements/{job_id}/runs/{run['id']}/result"

    def counts() -> tuple[int, int]:
        return store.trajectories.count(), len(bench_runs(store, job_id))

    before = counts()
    bad_cases = [
        ({**body, "signals": {**body["signals"], "p_im": body["signals"]["p_im"][:100]}}, "length"),
        ({**body, "units": {**body["units"], "p_im": "Pa"}}, "p_im"),
        ({**body, "units": {**body["units"], "p_im": "psi"}}, "p_im"),
        ({**body, "signals": {k: v[:200] for k, v in body["signals"].items()}}, "cover"),
    ]
    for bad, word in bad_cases:
        r = c.post(url, json=bad, headers=auth)
        assert r.status_code == 422, (word, r.text)
        assert word in r.json()["detail"], (word, r.json()["detail"])
    r = c.post(url, content=b"{not json", headers={**auth, "Content-Type": "application/json"})
    assert r.status_code == 422, r.text
    other = _session(store, cost_model_id)
    r = c.post(f"/api/v1/refinements/{other}/runs/{run['id']}/result", json=body, headers=auth)
    assert r.status_code == 404 and "not in refinement session" in r.json()["detail"]
    train = store.jobs.create("train", {}, None)
    r = c.post(f"/api/v1/refinements/{train.id}/runs/1/result", json=body, headers=auth)
    assert r.status_code == 404
    assert counts() == before  # nothing stored by any of them

    first = c.post(url, json=body, headers=auth)
    assert first.status_code == 201, first.text
    again = c.post(
        url,
        content=json.dumps(body, indent=1),
        headers={**auth, "Content-Type": "application/json"},
    )
    assert (
        again.status_code == 200 and again.json()["trajectory_id"] == first.json()["trajectory_id"]
    )
    assert counts() == (before[0] + 1, before[1] + 1)  # the same result twice: one run
    different = _bench_body(run, seed=7)
    r = c.post(url, json=different, headers=auth)
    assert r.status_code == 409 and "different result" in r.json()["detail"]
    assert counts() == (before[0] + 1, before[1] + 1)
    stored = store.trajectories.get(first.json()["trajectory_id"])
    assert stored.source.value == "bench" and stored.job_id == job_id
    listed = c.get(f"/api/v1/refinements/{job_id}/runs/{run['id']}", headers=auth).json()
    assert listed["status"] == "uploaded" and listed["trajectory_id"] == stored.id

    # The Grade page serves the bench run first, marked as one.
    _, token = store.users.create("grader", "calibrator")
    cal = {"Authorization": f"Bearer {token}"}
    nxt = c.get("/api/v1/labelling/next", headers=cal)
    assert nxt.status_code == 200 and nxt.json()["trajectory_id"] == stored.id
    assert nxt.json()["source"] == "bench"
    # with the log as measured beside the denoised response the features describe: the
    # same level, noisier
    series = nxt.json()["series"]
    for key in ("y1", "y2"):
        raw, clean = np.array(series[f"{key}_measured"]), np.array(series[key])
        assert raw.shape == clean.shape
        assert np.abs(raw - clean)[-50:].mean() < 0.1
        assert np.abs(np.diff(raw)).sum() > np.abs(np.diff(clean)).sum()
    status = c.get(f"/api/v1/refinements/{job_id}", headers=auth).json()
    assert status["runs_by_status"]["uploaded"] == 1 and status["regions"][0]["runs"] == 1


def test_csv_and_mat_uploads_are_read_like_json(
    store: Store, cost_model_id: int, client: tuple[TestClient, dict[str, str]]
) -> None:
    import io

    import scipy.io

    c, auth = client
    job_id = _session(store, cost_model_id)
    _propose(store, job_id, 1)
    [run] = session_runs(store, job_id, "requested")
    body = _bench_body(run)
    sig, dt = body["signals"], body["sample_time_s"]
    n = len(sig["p_im"])
    names = ("p_im", "egr_rate", "u_egr", "u_vgt", "u_th")
    units = {n: body["units"][n] for n in names}
    rows = ["t [s]," + ",".join(f"{n} [{units[n]}]" for n in names)]
    rows += [f"{k * dt!r}," + ",".join(repr(sig[n][k]) for n in names) for k in range(n)]
    url = f"/api/v1/refinements/{job_id}/runs/{run['id']}/result"
    r = c.post(url, content="\n".join(rows), headers={**auth, "Content-Type": "text/csv"})
    assert r.status_code == 201, r.text
    from_csv = r.json()["features"]
    buf = io.BytesIO()
    scipy.io.savemat(
        buf,
        {
            "t": np.arange(n) * dt,
            **{name: np.array(sig[name]) for name in names},
            "p_im_unit": units["p_im"],
            "egr_rate_unit": units["egr_rate"],
        },
    )
    r = c.post(
        url, content=buf.getvalue(), headers={**auth, "Content-Type": "application/x-matlab-data"}
    )
    # the same samples as the CSV: the same result, not a second one
    assert r.status_code == 200, r.text
    assert r.json()["features"] == pytest.approx(from_csv)


# ---------------------------------------------------------------- with workers


@pytest.fixture
def one_backend(database_url: str) -> None:
    if not database_url.startswith("sqlite"):
        pytest.skip("runs on SQLite; the engine's PostgreSQL path is the fault suite's")


class Grader:
    """A calibrator answering through HTTP what the Compare page serves (bench pairs first)."""

    def __init__(self, base_url: str, token: str) -> None:
        from mpctune.demo.client import ServiceClient
        from mpctune.expert import CALIBRATORS

        self.cal = CALIBRATORS["balanced"]
        self.client = ServiceClient(base_url, token)
        self.rng = np.random.default_rng(4)
        self.stop = threading.Event()
        self.paused = threading.Event()
        self.answers = 0
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        from mpctune.demo.campaign import compare_next

        while not self.stop.wait(0.3):
            if self.paused.is_set():
                continue
            try:
                self.answers += compare_next(self.client, self.cal, self.rng)
            except Exception:  # the service is busy or restarting a worker: ask again
                continue


@pytest.mark.slow
def test_a_session_runs_with_the_bench_client_process_across_a_worker_kill(
    store: Store, database_url: str, cost_model_id: int, tmp_path: Path, one_backend: None
) -> None:
    from mpctune.demo.server import LocalService

    set_id = _offline_set(store, cost_model_id, (1, REGION))
    _, engineer = store.users.create("engineer-1", "engineer")
    _, calibrator = store.users.create("calibrator-1", "calibrator")
    with LocalService(tmp_path / "svc", workers=1, database_url=database_url) as svc:
        base = f"{svc.base_url}/api/v1"
        auth = {"Authorization": f"Bearer {engineer}"}
        params = {"controller_set_id": set_id, **SMALL, "regions": [1, REGION]}
        r = httpx.post(f"{base}/refinements", json={"params": params}, headers=auth, timeout=30)
        assert r.status_code == 202, r.text
        job_id = r.json()["job"]["id"]
        client_log = (tmp_path / "bench-client.log").open("wb")
        argv = [
            sys.executable,
            "-m",
            "mpctune.cli",
            "bench-client",
            "--url",
            svc.base_url,
            "--token",
            engineer,
            "--session",
            str(job_id),
            "--poll-s",
            "0.3",
        ]
        bench = subprocess.Popen(argv, stdout=client_log, stderr=subprocess.STDOUT)
        grader = Grader(svc.base_url, calibrator)
        grader.paused.set()
        grader.thread.start()
        try:
            # Wait for the first runs to be uploaded, then kill the worker mid-session.
            deadline = time.monotonic() + 300
            while len(bench_runs(store, job_id)) < 2:
                assert time.monotonic() < deadline, svc.log.read_text()[-3000:]
                assert bench.poll() is None, (tmp_path / "bench-client.log").read_text()
                time.sleep(0.3)
            [worker] = store.workers.list()
            assert store.jobs.get(job_id).status is JobStatus.RUNNING
            os.kill(worker.pid, signal.SIGKILL)  # `mpctune serve` restarts it
            grader.paused.clear()
            done = wait_for(
                store,
                job_id,
                is_finished,
                timeout_s=600,
                describe=lambda: svc.log.read_text()[-4000:],
            )
            # the refined set reads and exports like any other
            refined_id = (done.result or {}).get("controller_set_id")
            for suffix in ("", ".mat", ".dcm"):
                got = httpx.get(f"{base}/controllers/{refined_id}{suffix}", headers=auth)
                assert got.status_code == 200, (suffix, got.text[:300])
        finally:
            grader.stop.set()
            try:  # the client stops by itself once the session has finished
                bench.wait(timeout=60)
            except subprocess.TimeoutExpired:
                bench.kill()
                bench.wait()
            client_log.close()
    assert done.status is JobStatus.SUCCEEDED, done.error
    state = load_state(store, job_id)
    assert state is not None
    uploads = bench_runs(store, job_id)
    runs = state["runs"]
    # every run uploaded once by the client process, each graded; none twice
    assert len(uploads) == len(runs) == len({u.run_id for u in uploads})
    assert all(r["attempt"] <= SMALL["runs_per_region"] for r in runs)
    assert {int(r["region"]) for r in runs} == {1, REGION}
    log = (tmp_path / "bench-client.log").read_text()
    assert "region" in log and bench.returncode == 0, log
    status = refine_status(store, done)
    assert status["result_controller_set_id"] == done.result["controller_set_id"]
    assert all(r["status"] == "closed" for r in status["regions"])
    # every candidate's bench run was compared with its incumbent's, through HTTP
    candidates = [r for r in runs if r["against"] is not None]
    assert candidates and status["bench_comparisons"] >= len(candidates)
    assert grader.answers >= len(candidates)  # (the Compare page serves other pairs after)
    refined = store.controller_sets.get(int(done.result["controller_set_id"]))
    assert len(refined.provenance["runs"]) == len(runs)
