"""The Campaigns page with a running campaign: round, grades still wanted, per-region status.

An engineer starts a small campaign from the page on the live server (two workers); once
its first round has delivered, the page shows the items wanted and each region's status and
confidence; a calibrator's grade of the item the Grade page serves first (the round's)
shows up on the page without a reload; cancelling from the page stops the campaign.
"""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest
from browser_harness import LiveServer, screenshot
from test_browser_app import assert_fits_width, sign_in

from mpctune.store import open_store
from mpctune.store.campaigns import load_state

pytestmark = [pytest.mark.browser, pytest.mark.slow]
Page = Any  # playwright.sync_api.Page


def _wanted(page: Page) -> int:
    text = page.locator("#grades-wanted").inner_text()
    match = re.search(r"Grades still wanted: (\d+)", text)
    assert match, text
    return int(match.group(1))


def test_campaign_page_follows_a_running_campaign(page: Page, live_server: LiveServer) -> None:
    sign_in(page, live_server, live_server.users.engineer)
    page.goto(f"{live_server.base_url}/campaigns.html")
    page.wait_for_selector("body[data-ready='true']", timeout=20_000)
    page.fill("#c-rounds", "2")
    page.fill("#c-budget", "6")
    page.fill("#c-regions", "2, 9")
    page.fill("#c-n_initial", "3")
    page.fill("#c-iterations", "2")
    options = page.locator("#c-plant_set option").evaluate_all("os => os.map(o => o.value)")
    assert options == ["", "robust"]  # design model only, or the sets GET /plants names
    page.click("#campaign-start")
    page.wait_for_selector("#start-status:has-text('Campaign #')")
    job_id = int(re.search(r"#(\d+)", page.locator("#start-status").inner_text()).group(1))  # type: ignore[union-attr]

    # Train, tune and propose run in the workers; the page polls every 2 s meanwhile.
    page.wait_for_selector("#regions-body tr[data-region='9']", timeout=300_000)
    page.wait_for_function(
        "() => /Grades still wanted: [1-9]/"
        ".test(document.querySelector('#grades-wanted').innerText)",
        timeout=30_000,
    )
    wanted = _wanted(page)
    assert page.locator("#regions-body tr").count() == 2
    statuses = page.locator("#regions-body tr td:nth-child(2)").all_inner_texts()
    assert all(s.startswith("waiting for") or s.startswith("no items") for s in statuses), statuses
    sure = page.locator("#regions-body tr td:nth-child(8)").all_inner_texts()
    assert all(re.fullmatch(r"\d{1,3} %", s) for s in sure), sure
    assert page.locator("#rounds-body tr[data-round='1']").count() == 1
    assert "Grade" in page.locator("#campaign-summary").inner_text()
    assert_fits_width(page)
    screenshot(page, "campaign-running")

    # A calibrator grades what the Grade page serves first: the round's item.
    store = open_store(live_server.database_url)
    try:
        state = load_state(store, job_id)
    finally:
        store.close()
    assert state is not None
    grade_items = {
        int(i["trajectory_id"]) for i in state["rounds"][0]["items"] if i["kind"] == "grade"
    }
    auth = {"Authorization": f"Bearer {live_server.users.calibrator}"}
    with httpx.Client(base_url=f"{live_server.base_url}/api/v1", headers=auth) as api:
        item = api.get("/labelling/next").json()
        assert item["trajectory_id"] in grade_items
        posted = api.post(
            "/labels",
            json={"trajectory_id": item["trajectory_id"], "grade": 6.5, "client_key": "camp-1"},
        )
        assert posted.status_code == 201, posted.text
    page.wait_for_function(
        f"() => /Grades still wanted: {wanted - 1}\\b/.test("
        "document.querySelector('#grades-wanted').innerText)",
        timeout=15_000,
    )

    page.click("#campaign-cancel")
    page.wait_for_selector("#campaign-summary .state-cancelled", timeout=60_000)
