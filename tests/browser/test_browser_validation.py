"""Validation in the browser: the deploy verdict banner, default-vs-tuned step responses on
both plants side by side, the per-plant tables, and the plant controls of the Jobs form.

Two controller sets are stored in the live server's database: the default weights, then a
set with R a thousand times smaller (chatters on the higher-fidelity plant).  Their
validations are computed by the validate job's own code, so the page shows what a job stores.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from browser_harness import LiveServer, screenshot, serious_axe_violations
from test_browser_app import assert_fits_width, sign_in, wait_job

from mpctune.jobs.controllers import region_entry
from mpctune.jobs.params import ValidateParams
from mpctune.jobs.validate import run_validation
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.store import open_store

pytestmark = pytest.mark.browser
Page = Any  # playwright.sync_api.Page
REGION = 5


def _store_set(store: Any, weights: Weights, **provenance: Any) -> int:
    regions = default_regions().regions
    entries = [
        region_entry(r, regions[r].theta, weights, score_default=None, score_tuned=None)
        for r in (2, REGION)
    ]
    record = {"plant": "airpath4", **provenance}
    return int(store.controller_sets.add(regions=entries, provenance=record).id)


#: A polish record as a tune job stores it (``mpctune.tuning.PolishedSet.to_dict``).
POLISH = {
    "plant": "wahlstrom", "factor": 3.0, "cycle_tolerance": 0.05, "kept": [2, REGION],
    "rounds": [{
        "kept": [2] if k == 0 else [],
        "regions": [{"region": r, "cost_before": 5.0, "candidates": [], "evaluations": 193}
                    for r in (2, REGION)],
        "cycle": [{"region": 2, "candidate": c, "boost_ratio": 1.0, "egr_ratio": 1.0,
                   "kept": k == 0 and c == 1} for c in range(2)],
    } for k in range(2)],
    "fell_back": [REGION],
    "fallback": [{"region": REGION, "power": 0.5, "boost_ratio": 1.0, "egr_ratio": 0.9,
                  "kept": True}],
}  # fmt: skip


def _validate(store: Any, set_id: int, *, eudc: bool) -> None:
    record = store.controller_sets.get(set_id)
    params = ValidateParams(controller_set_id=set_id, regions=[REGION], eudc=eudc)
    summary, series = run_validation(store, record, params, lambda fraction, message: None)
    store.validations.add(set_id, plants=summary["plants"], summary=summary, series=series)


@pytest.fixture(scope="module")
def validated_sets(live_server: LiveServer) -> Iterator[dict[str, int]]:
    """``{"fit": id, "unfit": id}``: the default weights, then a chattering set (validated)."""
    store = open_store(live_server.database_url)
    d = Weights.default()
    fit = _store_set(store, d, polish=POLISH)
    unfit = _store_set(store, Weights(P=d.P, Q=d.Q, R=d.R * 1e-3))
    _validate(store, fit, eudc=False)
    _validate(store, unfit, eudc=True)
    # A tune is admitted only when a cost model exists; the form test cancels its job at once.
    store.cost_models.add(
        "browser-form", b"not a model: the job is cancelled before use", metrics={},
        feature_set="extended", provenance={}, n_labels=40,
    )  # fmt: skip
    store.close()
    yield {"fit": fit, "unfit": unfit}


def _submit_as_filled(page: Page, fields: dict[str, str]) -> int:
    """Fill text ``fields`` of the form on screen (its other controls as set), submit; job id."""
    for name, value in fields.items():
        page.fill(f"#f-{name}", value)
    page.click("#job-submit")
    status = page.wait_for_selector("#submit-status:has-text('Job #')", timeout=10_000).inner_text()
    job_id = int(status.split("#", 1)[1].split(" ", 1)[0])
    page.wait_for_selector(f"tr[data-job-id='{job_id}']", timeout=10_000)
    return job_id


def _api(server: LiveServer, path: str) -> Any:
    headers = {"Authorization": f"Bearer {server.users.engineer}"}
    return httpx.get(f"{server.base_url}/api/v1{path}", headers=headers, timeout=30).json()


def test_verdict_banner_and_plants_side_by_side(
    page: Page, live_server: LiveServer, validated_sets: dict[str, int]
) -> None:
    unfit = validated_sets["unfit"]
    sign_in(page, live_server, live_server.users.engineer, next_page="jobs.html")
    page.goto(f"{live_server.base_url}/controllers.html?id={unfit}")
    page.wait_for_selector("#verdict[data-verdict='unfit']", timeout=20_000)
    assert "Not fit to deploy" in page.inner_text("#verdict")
    reasons = page.locator("#verdict-reasons li").all_inner_texts()
    expected = _api(live_server, f"/controllers/{unfit}")["verdict"]["reasons"]
    assert reasons == expected and any(
        r.startswith(f"wahlstrom, region {REGION}:") for r in reasons
    )
    # The banner is red: the unfit colours of the stylesheet, not the neutral ones.
    colour = page.evaluate("getComputedStyle(document.getElementById('verdict')).color")
    assert colour == "rgb(155, 28, 28)"

    for plant in ("airpath4", "wahlstrom"):
        page.wait_for_selector(f"#cmp-{plant}-y1 .main-svg", timeout=20_000)
        page.wait_for_selector(f"#cmp-{plant}-y2 .main-svg", timeout=20_000)
    left = page.locator("#cmp-airpath4-y1").bounding_box()
    right = page.locator("#cmp-wahlstrom-y1").bounding_box()
    assert left is not None and right is not None
    assert abs(left["y"] - right["y"]) < 2.0 and right["x"] >= left["x"] + left["width"] - 1.0
    names = page.evaluate("document.getElementById('cmp-wahlstrom-y1').data.map((d) => d.name)")
    assert {"default weights", "tuned", "previous set", "reference"} <= set(names)
    # The plotted default response is the one the API serves for that plant.
    served = _api(live_server, f"/controllers/{unfit}/responses?plant=wahlstrom&region={REGION}")
    drawn = page.evaluate(
        "document.getElementById('cmp-wahlstrom-y1').data"
        ".find((d) => d.name === 'default weights').y"
    )
    assert drawn == served["default"]["y1"]

    row = page.locator(f"#comparison-tables tr[data-plant='wahlstrom'][data-region='{REGION}']")
    assert row.count() == 1
    flags = row.locator("td.flags").first.inner_text()
    assert "chattering" in flags or "oscillating" in flags
    assert page.locator("#features-table tbody tr").count() >= 8
    eudc = page.locator("#eudc-body tr[data-plant='wahlstrom'] td.worse")
    assert eudc.count() == 1 and float(eudc.inner_text()) > 1.0
    assert page.locator("#validations-body tr[data-validation-id]").count() == 1
    assert_fits_width(page)
    screenshot(page, "controllers-verdict")

    page.goto(f"{live_server.base_url}/controllers.html?id={validated_sets['fit']}")
    page.wait_for_selector("#verdict[data-verdict='fit']", timeout=20_000)
    assert "Fit to deploy over what was checked" in page.inner_text("#verdict")
    provenance = dict(
        zip(
            page.locator("#provenance dt").all_inner_texts(),
            page.locator("#provenance dd").all_inner_texts(),
            strict=True,
        )
    )
    expected = (
        "on wahlstrom, 2 rounds: kept in region 2 of 2 polished; fell back to calmer or "
        f"default weights in region {REGION} (5 drive cycles)"
    )
    assert provenance["polish"] == expected
    assert page.locator("#verdict-reasons li").count() == 0
    assert page.locator("#eudc-card").is_hidden()  # validated without the EUDC
    assert page.page_errors == []


def test_plant_controls_of_the_jobs_form(
    page: Page, live_server: LiveServer, validated_sets: dict[str, int]
) -> None:
    sign_in(page, live_server, live_server.users.engineer, next_page="jobs.html")
    page.click("#kind-tabs button[data-kind='tune']")
    sets = page.locator("#f-plant_set option").evaluate_all("(os) => os.map((o) => o.value)")
    assert sets == ["", "design", "robust"]
    assert page.locator("#f-aggregate option").all_inner_texts()[1:] == [
        "mean",
        "worst",
        "quantile",
    ]
    assert not page.is_checked("#f-offset_free")
    assert page.input_value("#f-polish_candidates") == "128"
    page.select_option("#f-plant_set", "robust")
    page.select_option("#f-aggregate", "worst")
    page.check("#f-offset_free")
    assert page.is_checked("#f-cycle_fallback")  # on by default
    page.uncheck("#f-cycle_fallback")
    filled = {"regions": "0", "n_initial": "1", "iterations": "0", "polish_candidates": "16"}
    tune = _submit_as_filled(page, filled)
    params = _api(live_server, f"/jobs/{tune}")["params"]
    assert params["plant_set"] == "robust" and params["aggregate"] == "worst"
    assert params["polish_candidates"] == 16
    assert params["offset_free"] is True and params["cycle_fallback"] is False
    httpx.post(  # not needed further: free the workers (409 if it already ended)
        f"{live_server.base_url}/api/v1/jobs/{tune}/cancel",
        headers={"Authorization": f"Bearer {live_server.users.engineer}"},
    )

    page.click("#kind-tabs button[data-kind='validate']")
    boxes = page.locator("#f-plants input[type='checkbox']")
    plants = [p["name"] for p in _api(live_server, "/plants")["plants"]]
    assert boxes.evaluate_all("(bs) => bs.map((b) => b.value)") == plants
    assert page.is_checked("#f-plants-airpath4") and page.is_checked("#f-plants-wahlstrom")
    assert not page.is_checked("#f-plants-airpath4-lag")
    # Nothing checked: the server's 422 names the field.
    page.uncheck("#f-plants-airpath4")
    page.uncheck("#f-plants-wahlstrom")
    page.click("#job-submit")
    error = page.wait_for_selector(".error", timeout=10_000).inner_text()
    assert "422" in error and "plants" in error
    page.click(".error .dismiss")

    unfit = validated_sets["unfit"]
    page.select_option("#f-controller_set_id", str(unfit))
    page.check("#f-plants-wahlstrom")
    page.uncheck("#f-eudc")
    job = _submit_as_filled(page, {"regions": str(REGION)})
    wait_job(page, job, 120)
    assert page.get_attribute(f"tr[data-job-id='{job}']", "data-status") == "succeeded"
    params = _api(live_server, f"/jobs/{job}")["params"]
    assert params["plants"] == ["wahlstrom"] and params["eudc"] is False
    validations = _api(live_server, f"/controllers/{unfit}/validations")
    assert len(validations) == 2 and validations[0]["plants"] == ["wahlstrom"]
    assert validations[0]["fit_to_deploy"] is False
    assert page.page_errors == []


def test_controllers_and_models_open_the_newest_with_named_matrices(
    page: Page, live_server: LiveServer, validated_sets: dict[str, int]
) -> None:
    """Without ``?id=`` both pages open the newest entry; P, Q, R name their states/inputs."""
    store = open_store(live_server.database_url)
    try:
        ids = [
            store.cost_models.add(
                name, b"no artifact", metrics={}, feature_set="extended", provenance={},
                n_labels=10,
            ).id
            for name in ("older", "newer")
        ]  # fmt: skip
    finally:
        store.close()
    sign_in(page, live_server, live_server.users.engineer, "controllers.html")
    newest_set = max(validated_sets.values())
    assert int(page.get_attribute("body", "data-controller-id")) == newest_set
    page.wait_for_selector("[data-matrix='R'] table.matrix")
    states = ["p_im", "p_em", "W_c", "F_egr"]
    for name, axis in (("P", states), ("Q", states), ("R", ["u_thr", "u_egr", "u_vgt"])):
        table = f"[data-matrix='{name}'] table.matrix"
        assert page.locator(f"{table} thead th").all_inner_texts() == axis
        assert page.locator(f"{table} tbody th").all_inner_texts() == axis
        assert page.locator(f"{table} tbody tr").count() == len(axis)
    assert "input weight" in page.inner_text("[data-matrix='R'] caption")
    assert_fits_width(page)
    assert serious_axe_violations(page) == []
    screenshot(page, "controllers-named-matrices")
    page.goto(f"{live_server.base_url}/models.html")
    page.wait_for_selector("body[data-ready='true']", timeout=20_000)
    assert int(page.get_attribute("body", "data-model-id")) == max(ids)
    rows = page.locator("#models-body tr").evaluate_all("rs => rs.map((r) => Number(r.dataset.id))")
    assert rows == sorted(rows, reverse=True) and rows[0] == max(ids)
    assert page.page_errors == []
