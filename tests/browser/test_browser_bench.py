"""Bench runs on the Grade and Compare pages (issue 17), in Chromium.

A refinement session whose offline run and one candidate run have been uploaded: the Grade
page serves a bench run first and marks it as one; the Compare page offers the candidate's
bench run against the incumbent's and marks both; the Bench page shows the session's runs
and opens a new session.  Screenshots: bench-grade.png, bench-compare.png, bench-page.png.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from browser_harness import LiveServer, screenshot
from browser_seeding import seed_browser_data

from mpctune.demo.server import LocalService

pytestmark = pytest.mark.browser


def _seed_session(database_url: str) -> tuple[int, int]:
    """A running refinement session with two uploaded runs: their trajectory ids and the
    session's id."""
    from mpctune.jobs.controllers import region_entry
    from mpctune.jobs.refine import parse_params, receive_result, session_runs
    from mpctune.mpc import Weights
    from mpctune.plant import default_regions
    from mpctune.refine import BenchPlant, apply_knobs, calmer
    from mpctune.store import JobStatus, open_store
    from mpctune.store.bench_runs import save_state

    store = open_store(database_url)
    try:
        region = default_regions()[5]
        entry = region_entry(
            5, region.theta, Weights.default(), score_default=None, score_tuned=None
        )
        cset = store.controller_sets.add(regions=[entry], provenance={"source": "tests"})
        params = parse_params({"controller_set_id": cset.id, "evidence": "both"})
        job = store.jobs.create("refine", params.model_dump(mode="json"), None)
        store.jobs.update(job.id, status=JobStatus.RUNNING)
        knobs = calmer(2.0).tolist()
        calm = apply_knobs(Weights.default(), knobs)
        runs = [
            {"id": 1, "region": 5, "attempt": 1, "knobs": [0.0] * 8, "purpose": "incumbent",
             "weights": Weights.default().to_dict(), "against": None, "iteration": 1,
             "twin_grade": 5.0},
            {"id": 2, "region": 5, "attempt": 2, "knobs": knobs, "purpose": "candidate",
             "weights": calm.to_dict(), "against": 1, "iteration": 2, "twin_grade": 5.2},
        ]  # fmt: skip
        regions = {"5": {"status": "open", "incumbent_run": 1, "baseline_run": 1}}
        save_state(store, job.id, {"iteration": 2, "regions": regions, "runs": runs})
        bench = BenchPlant(seed=1)
        ids = []
        for run in session_runs(store, job.id):
            body = json.dumps(bench.run(run, run_seed=run["id"])).encode()
            record, _, _ = receive_result(
                store,
                job_id=job.id,
                run_id=run["id"],
                content_type="application/json",
                body=body,
                uploaded_by=None,
            )
            ids.append(record.trajectory_id)
        return ids[0], ids[1], job.id
    finally:
        store.close()


@pytest.fixture(scope="module")
def bench_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[LiveServer, Any]]:
    """``mpctune serve`` (API and pages only) over a store holding two bench runs."""
    from mpctune.store import open_store

    root: Path = tmp_path_factory.mktemp("bench-browser")
    database_url = f"sqlite:///{root / 'app.db'}"
    store = open_store(database_url)
    users = seed_browser_data(store, n_trajectories=4, n_synthetic_labels=0)
    store.close()
    ids = _seed_session(database_url)
    with LocalService(root, workers=0, database_url=database_url) as service:
        yield LiveServer(service.base_url, database_url, users, service.log), ids


def _sign_in(page: Any, server: LiveServer, next_page: str, token: str) -> None:
    page.goto(f"{server.base_url}/index.html?next={next_page}")
    page.fill("#token", token)
    page.click("#signin-button")
    page.wait_for_selector("body[data-ready='true']", timeout=30_000)


def test_the_pages_serve_and_mark_bench_runs(page: Any, bench_server: Any) -> None:
    server, (incumbent, candidate, _) = bench_server
    _sign_in(page, server, "grade.html", server.users.calibrator)
    page.wait_for_function(
        "/bench run/.test(document.querySelector('#meta')?.textContent ?? '')", timeout=30_000
    )
    meta = page.inner_text("#meta")
    assert f"#{incumbent}" in meta or f"#{candidate}" in meta, meta
    # the log as measured is drawn (grey) behind the denoised response, on both outputs
    names = page.evaluate(
        "[...document.querySelectorAll('.js-plotly-plot')]"
        ".map(d => (d.data ?? []).map(t => t.name))"
    )
    drawn = [n for plot in names for n in plot]
    assert "boost measured" in drawn and "EGR measured" in drawn, names
    screenshot(page, "bench-grade")
    page.goto(f"{server.base_url}/compare.html")
    page.wait_for_selector("#pair .buffer.front [data-title='a']", timeout=30_000)
    title_b = "#pair .buffer.front [data-title='b']"
    page.wait_for_function(
        f'/bench run/.test(document.querySelector("{title_b}").textContent)', timeout=30_000
    )
    a = page.inner_text("#pair .buffer.front [data-title='a']")
    b = page.inner_text("#pair .buffer.front [data-title='b']")
    assert {f"#{candidate}", f"#{incumbent}"} <= set(a.split() + b.split()), (a, b)
    assert "bench run" in a and "bench run" in b
    screenshot(page, "bench-compare")
    assert not page.page_errors, page.page_errors


def test_the_bench_page_shows_a_session_and_opens_one(page: Any, bench_server: Any) -> None:
    server, (_, _, job_id) = bench_server
    _sign_in(page, server, "bench.html", server.users.engineer)
    page.goto(f"{server.base_url}/bench.html?id={job_id}")
    page.wait_for_selector("#runs-body tr[data-run='2']", timeout=30_000)
    assert "1 answered" not in page.inner_text("#runs-by-status")  # nothing compared yet
    assert "2 waiting for the calibrators" in page.inner_text("#runs-by-status")
    row = page.inner_text("#runs-body tr[data-run='2']")
    assert "candidate" in row and "uploaded" in row, row
    # the knobs it moved, by name (the offline run moved none)
    assert "r_throttle ×2.00, r_egr_valve ×2.00, r_vgt ×2.00" in row and "q_p_im" not in row, row
    assert "offline" in page.inner_text("#runs-body tr[data-run='1']")
    assert "2 of 6" in page.inner_text("#regions-body tr[data-region='5']")
    screenshot(page, "bench-page")
    page.select_option("#r-evidence", "grade")
    page.fill("#r-runs_per_region", "4")
    page.click("#refine-open")
    # The seeded set names no cost model: the page says so, and how to fix it.
    page.wait_for_selector("#errors .error", timeout=30_000)
    error = page.inner_text("#errors")
    assert "409" in error and "give params.cost_model_id" in error, error
    assert "Not opened" in page.inner_text("#open-status")
    assert not page.page_errors, page.page_errors
