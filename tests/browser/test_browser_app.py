"""The browser app end to end: headless Chromium against a live ``mpctune serve``.

Each test signs in through the page, drives it from the keyboard or mouse as a calibrator or
engineer would, and checks the effect in the database through the store API. Screenshots of
every page go to tests/screenshots/.
"""

from __future__ import annotations

import itertools
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import scipy.io
from browser_harness import LiveServer, screenshot

from mpctune.store import open_store

pytestmark = pytest.mark.browser

RENDER_BUDGET_MS = 150.0
Page = Any  # playwright.sync_api.Page (untyped here to keep the import lazy)


def sign_in(page: Page, server: LiveServer, token: str, next_page: str | None = None) -> None:
    """Sign in through index.html and wait for the landing page to be ready."""
    query = f"?next={next_page}" if next_page else ""
    page.goto(f"{server.base_url}/index.html{query}")
    page.fill("#token", token)
    page.click("#signin-button")
    page.wait_for_selector("body[data-ready='true']", timeout=20_000)


def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    """Poll ``condition`` every 0.1 s until true; fail with ``what`` after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def shown_trajectory(page: Page) -> int:
    return int(page.get_attribute("body", "data-trajectory-id"))


def wait_drawn_ahead(page: Page) -> None:
    """Wait, as a calibrator's reading time would, until the next item is drawn ahead.

    Without prefetch support on the server (it hands out the shown item again) there is
    nothing to wait for: the page then fetches and draws after each grade.
    """
    page.wait_for_function(
        "() => document.body.dataset.drawnAhead !== undefined"
        " || document.body.dataset.prefetchWorks === 'false'",
        timeout=10_000,
    )


def assert_fits_width(page: Page) -> None:
    """No horizontal scrolling at the current viewport."""
    overflow = page.evaluate(
        "document.documentElement.scrollWidth - document.documentElement.clientWidth"
    )
    assert overflow <= 0, f"page is {overflow} px wider than the viewport"


def test_bad_token_shows_the_api_error(page: Page, live_server: LiveServer) -> None:
    page.goto(f"{live_server.base_url}/index.html")
    page.fill("#token", "not-a-valid-token")
    page.click("#signin-button")
    error = page.wait_for_selector(".error", timeout=10_000)
    assert "401" in error.inner_text()
    screenshot(page, "signin-error")
    assert page.evaluate("sessionStorage.getItem('mpctune.token')") is None


def test_calibrator_nav_shows_grading_pages_only(page: Page, live_server: LiveServer) -> None:
    sign_in(page, live_server, live_server.users.calibrator)
    assert page.url.endswith("/grade.html")
    assert page.locator("#nav ul a").all_inner_texts() == ["Grade", "Compare", "My labels"]
    page.goto(f"{live_server.base_url}/jobs.html")
    page.wait_for_selector("body[data-ready='true']")
    assert page.locator("#submit-card").is_hidden()


def test_admin_creates_a_user_with_a_working_token(page: Page, live_server: LiveServer) -> None:
    sign_in(page, live_server, live_server.users.admin, next_page="users.html")
    assert page.locator("#nav ul a").all_inner_texts()[-1] == "Users"
    page.fill("#u-name", "new-calibrator")
    page.select_option("#u-role", "calibrator")
    page.click("#user-form button[type='submit']")
    token = page.wait_for_selector("#new-token:not([hidden]) #new-token-value").inner_text()
    screenshot(page, "users")
    store = open_store(live_server.database_url)
    user = store.users.by_token(token)
    store.close()
    assert user is not None and user.name == "new-calibrator" and user.role.value == "calibrator"


def test_grade_five_with_the_keyboard_and_undo(
    page: Page, live_server: LiveServer, capsys: pytest.CaptureFixture[str]
) -> None:
    sign_in(page, live_server, live_server.users.calibrator, next_page="grade.html")
    page.evaluate(
        "window.__renders = []; window.__draws = [];"
        "window.addEventListener('mpctune:rendered', (e) => window.__renders.push(e.detail));"
        "window.addEventListener('mpctune:drawn', (e) => window.__draws.push(e.detail.ms));"
    )
    store = open_store(live_server.database_url)
    cal = live_server.users.calibrator_id
    earlier = {label.id for label in store.labels.list(user_id=cal)}

    def new_labels() -> list[Any]:
        return [x for x in store.labels.list(user_id=cal) if x.id not in earlier]

    # 7, 3, 10 (typed "1" then "0"), 5.5 (5 then ↑), 8.
    keystrokes = [["7"], ["3"], ["1", "0"], ["5", "ArrowUp"], ["8"]]
    expected = [7.0, 3.0, 10.0, 5.5, 8.0]
    graded: list[int] = []
    for keys, grade in zip(keystrokes, expected, strict=True):
        wait_drawn_ahead(page)
        before = shown_trajectory(page)
        graded.append(before)
        for key in keys:
            page.keyboard.press(key)
        assert page.inner_text("#grade-value") == f"{grade:g}"
        if len(graded) == 3:
            screenshot(page, "grade")
        page.keyboard.press("Enter")
        page.wait_for_function(
            f"() => document.body.dataset.trajectoryId !== '{before}'", timeout=10_000
        )
    wait_until(lambda: len(new_labels()) == 5, 10, "five labels in the database")
    stored = {label.trajectory_id: label.grade for label in new_labels()}
    assert stored == dict(zip(graded, expected, strict=True))
    assert len(set(graded)) == 5

    page.keyboard.press("u")
    page.wait_for_function(
        f"() => document.body.dataset.trajectoryId === '{graded[-1]}'", timeout=10_000
    )
    wait_until(lambda: len(new_labels()) == 4, 10, "the undone label deleted")
    assert graded[-1] not in {label.trajectory_id for label in new_labels()}
    assert page.inner_text("#grade-value") == "8"
    assert page.inner_text("#p-session") == "4"
    page.keyboard.press("s")  # skip the undone response: another one is shown
    page.wait_for_function(
        f"() => document.body.dataset.trajectoryId !== '{graded[-1]}'", timeout=10_000
    )
    page.wait_for_selector(f"#status:has-text('Skipped #{graded[-1]}')", timeout=10_000)
    page.keyboard.press("?")
    assert page.locator("#help").is_visible()
    screenshot(page, "grade-shortcuts")
    page.keyboard.press("Escape")
    for key in ["p", "a"]:  # physical units, then actuator inputs; each redraws
        drawn = page.get_attribute("body", "data-rendered-at")
        page.keyboard.press(key)
        page.wait_for_function(
            f"() => document.body.dataset.renderedAt !== '{drawn}'", timeout=10_000
        )
    assert page.locator(".buffer.front [data-plot='u']").is_visible()
    assert "kPa" in page.inner_text(".buffer.front [data-plot='y1']")
    screenshot(page, "grade-physical-inputs")

    assert_fits_width(page)
    page.set_viewport_size({"width": 2560, "height": 1440})
    page.wait_for_timeout(300)  # plotly's responsive resize
    screenshot(page, "grade-large-monitor")

    renders = page.evaluate("window.__renders")[:5]  # the five Enters (then skip, toggles)
    ms = [r["ms"] for r in renders]
    assert len(ms) == 5
    median = statistics.median(ms)
    swapped = sum(bool(r["swapped"]) for r in renders)
    with capsys.disabled():  # shown in every run, not only with -s
        print(
            f"\nenter_to_next_plot median_ms={median:.1f} samples={[round(m, 1) for m in ms]}"
            f" drawn_ahead={swapped}/5"
            f" plotly_draw_median_ms={statistics.median(page.evaluate('window.__draws')):.1f}"
        )
    assert median <= RENDER_BUDGET_MS
    assert page.page_errors == []
    store.close()


def test_a_rejected_grade_is_shown_and_its_response_comes_back(
    page: Page, live_server: LiveServer
) -> None:
    sign_in(page, live_server, live_server.users.calibrator, next_page="grade.html")
    refused = {"error": "unavailable", "detail": "database unavailable, retry"}

    def refuse(route: Any) -> None:
        if route.request.method == "POST":
            route.fulfill(status=503, json=refused)
        else:
            route.continue_()

    page.route("**/api/v1/labels", refuse)
    wait_drawn_ahead(page)
    first = shown_trajectory(page)
    page.keyboard.press("6")
    page.keyboard.press("Enter")
    error = page.wait_for_selector(".error", timeout=10_000).inner_text()
    assert "503" in error and refused["detail"] in error and f"#{first}" in error
    page.wait_for_selector("#p-session:text-is('0')", timeout=5_000)
    screenshot(page, "grade-error")
    page.unroute("**/api/v1/labels")
    # The refused response is queued again: grading the one on screen brings it back.
    page.keyboard.press("5")
    page.keyboard.press("Enter")
    page.wait_for_function(
        f"() => document.body.dataset.trajectoryId === '{first}'", timeout=10_000
    )


def test_a_grade_refused_as_graded_already_is_not_queued_again(
    page: Page, live_server: LiveServer
) -> None:
    """A 409 (graded already, e.g. in another tab) is shown; grading it again cannot succeed,
    so the response does not come back."""
    sign_in(page, live_server, live_server.users.calibrator, next_page="grade.html")
    refused = {"error": "conflict", "detail": "trajectory 1: graded by you already"}

    def refuse(route: Any) -> None:
        if route.request.method == "POST":
            route.fulfill(status=409, json=refused)
        else:
            route.continue_()

    page.route("**/api/v1/labels", refuse)
    wait_drawn_ahead(page)
    first = shown_trajectory(page)
    page.keyboard.press("6")
    page.keyboard.press("Enter")
    error = page.wait_for_selector(".error", timeout=10_000).inner_text()
    assert "409" in error and "you graded it already" in error and f"#{first}" in error
    page.wait_for_selector("#p-session:text-is('0')", timeout=5_000)
    page.unroute("**/api/v1/labels")
    second = shown_trajectory(page)
    assert second != first
    page.keyboard.press("5")
    page.keyboard.press("Enter")
    page.wait_for_function(
        f"() => document.body.dataset.trajectoryId !== '{second}'", timeout=10_000
    )
    assert shown_trajectory(page) != first


def test_compare_two_pairs(page: Page, live_server: LiveServer) -> None:
    sign_in(page, live_server, live_server.users.calibrator, next_page="compare.html")
    assert_fits_width(page)
    screenshot(page, "compare")
    pairs = []
    for key in ["ArrowLeft", "="]:
        pair = page.get_attribute("body", "data-pair")
        pairs.append(tuple(int(x) for x in pair.split(",")))
        # The next pair (sharing no trajectory with this one) is drawn behind it ...
        ahead = page.wait_for_selector("body[data-drawn-ahead]", timeout=10_000)
        drawn_ahead = ahead.get_attribute("data-drawn-ahead")
        assert not set(drawn_ahead.split(",")) & set(pair.split(","))
        page.keyboard.press(key)
        page.wait_for_function(f"() => document.body.dataset.pair !== '{pair}'", timeout=10_000)
        # ... so choosing only swaps the buffers.
        assert page.get_attribute("body", "data-pair") == drawn_ahead
        assert page.get_attribute("body", "data-shown-by") == "swap"
        title_a = page.inner_text("#pair .buffer.front [data-title='a']")
        assert f"trajectory #{drawn_ahead.split(',')[0]} " in title_a
    store = open_store(live_server.database_url)
    cal = live_server.users.calibrator_id
    wait_until(lambda: len(store.comparisons.list(user_id=cal)) == 2, 10, "two comparisons stored")
    stored = [(c.a_id, c.b_id, str(c.outcome.value)) for c in store.comparisons.list(user_id=cal)]
    assert stored == [(*pairs[0], "a"), (*pairs[1], "tie")]
    assert page.page_errors == []
    store.close()


def wait_job(page: Page, job_id: int, timeout_s: float) -> list[float]:
    """Follow job ``job_id``'s row on the jobs page until it finishes; the progress seen."""
    row = page.locator(f"tr[data-job-id='{job_id}']")
    seen: list[float] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        status = row.get_attribute("data-status")
        seen.append(float(row.get_attribute("data-progress")))
        if status in ("succeeded", "failed", "cancelled"):
            return seen
        page.wait_for_timeout(250)
    raise AssertionError(
        f"job {job_id} still {row.get_attribute('data-status')} after {timeout_s} s"
    )


def submit_from_form(page: Page, kind: str, fields: dict[str, str]) -> int:
    """Fill the jobs page's form for ``kind`` and submit; the new job's id."""
    page.click(f"#kind-tabs button[data-kind='{kind}']")
    for name, value in fields.items():
        page.fill(f"#f-{name}", value)
    page.click("#job-submit")
    status = page.wait_for_selector("#submit-status:has-text('Job #')", timeout=10_000).inner_text()
    job_id = int(status.split("#", 1)[1].split(" ", 1)[0])
    page.wait_for_selector(f"tr[data-job-id='{job_id}']", timeout=10_000)
    return job_id


def test_jobs_page_warns_when_no_worker_is_online(page: Page, live_server: LiveServer) -> None:
    # The server's workers are alive; answer the workers request as if all had died.
    dead = [
        {"executor_id": "h-w0", "hostname": "h", "pid": 1, "started_at": "2026-12-12T10:00:00Z",
         "last_seen": "2026-12-12T10:01:00Z", "alive": False, "claimed_by": None},
    ]  # fmt: skip
    page.route("**/api/v1/workers", lambda route: route.fulfill(json=dead))
    sign_in(page, live_server, live_server.users.engineer, next_page="jobs.html")
    page.wait_for_selector("#workers-status[data-alive='0']", timeout=10_000)
    assert "No job worker is online" in page.inner_text("#workers-status")
    assert "warn" in (page.get_attribute("#workers-status", "class") or "")


@pytest.mark.slow
def test_train_and_tune_jobs_then_controller_download(
    page: Page, live_server: LiveServer, tmp_path: Path
) -> None:
    sign_in(page, live_server, live_server.users.engineer, next_page="jobs.html")
    # The server's two local workers are online (their heartbeats), named on the page.
    page.wait_for_selector("#workers-status[data-alive='2']", timeout=30_000)
    assert "Workers online: 2" in page.inner_text("#workers-status")
    # A validate job without a controller set: the 422 and its field are shown in full.
    page.click("#kind-tabs button[data-kind='validate']")
    page.click("#job-submit")
    error = page.wait_for_selector(".error", timeout=10_000).inner_text()
    assert "422" in error
    assert "controller_set_id" in error
    screenshot(page, "jobs-error")
    page.click(".error .dismiss")
    train = submit_from_form(page, "train", {"ensemble": "1"})
    assert wait_job(page, train, 90)[-1] == pytest.approx(1.0)
    assert page.get_attribute(f"tr[data-job-id='{train}']", "data-status") == "succeeded"

    page.reload()
    page.wait_for_selector("body[data-ready='true']")
    tune = submit_from_form(page, "tune", {"regions": "", "n_initial": "1", "iterations": "1"})
    seen = wait_job(page, tune, 120)
    row = f"tr[data-job-id='{tune}']"
    assert page.get_attribute(row, "data-status") == "succeeded", page.inner_text(row)
    assert seen[-1] == pytest.approx(1.0)
    assert "100 %" in page.inner_text(row)
    assert_fits_width(page)
    assert all(b >= a for a, b in itertools.pairwise(seen)), seen

    # Validate the new set over the EUDC from the same page, so its cycle plot exists.
    page.reload()
    page.wait_for_selector("body[data-ready='true']")
    validate = submit_from_form(page, "validate", {})
    wait_job(page, validate, 120)
    validated = f"tr[data-job-id='{validate}']"
    status = page.get_attribute(validated, "data-status")
    assert status == "succeeded", page.inner_text("#jobs-body")

    # A large generate job, cancelled from its row.
    generate = submit_from_form(page, "generate", {"n_closed_loop": "400", "n_synthetic": "0"})
    page.click(f"tr[data-job-id='{generate}'] button[data-cancel]")
    wait_job(page, generate, 30)
    assert page.get_attribute(f"tr[data-job-id='{generate}']", "data-status") == "cancelled"
    screenshot(page, "jobs")

    page.click(f"{row} a[href^='controllers.html']")
    page.wait_for_selector("body[data-ready='true']", timeout=20_000)
    assert page.locator("[data-matrix='P'] table.matrix tbody tr").count() == 4
    page.wait_for_selector("#cycle-boost .main-svg", timeout=20_000)
    assert "tracking" not in page.inner_text("#cycle-note").lower()
    assert page.locator("#tracking dt").count() >= 2
    assert_fits_width(page)
    screenshot(page, "controllers")
    with page.expect_download() as info:
        page.click("#download-mat")
    target = tmp_path / "controller.mat"
    info.value.save_as(target)
    mat = scipy.io.loadmat(target)
    controller_id = int(page.get_attribute("body", "data-controller-id"))
    shown = httpx.get(
        f"{live_server.base_url}/api/v1/controllers/{controller_id}",
        headers={"Authorization": f"Bearer {live_server.users.engineer}"},
    ).json()
    # One slice per region of the set (docs/api.md says 12: a set tuned on fewer regions
    # holds fewer), equal to the matrices the page shows.
    n = len(shown["regions"])
    assert np.asarray(mat["P"]).shape == (4, 4, n)
    assert np.asarray(mat["R"]).shape == (3, 3, n)
    for k, region in enumerate(shown["regions"]):
        for name in ("P", "Q", "R"):
            np.testing.assert_allclose(mat[name][:, :, k], region[name], rtol=1e-12)

    page.goto(f"{live_server.base_url}/models.html")
    page.wait_for_selector("body[data-ready='true']", timeout=20_000)
    assert page.locator("#metrics table, #metrics dl").count() == 1
    assert_fits_width(page)
    with page.expect_download() as csv_info:
        page.click("#labels-csv")
    csv_path = tmp_path / "labels.csv"
    csv_info.value.save_as(csv_path)
    assert "trajectory_id" in csv_path.read_text().splitlines()[0]
    screenshot(page, "models")
    assert page.page_errors == []
