"""What a calibrator meets in the browser (issue 14), in Chromium at 1440×900 and 390×844.

The settling band drawn from the feature code, a layout without horizontal overflow, keyboard
traps, reload keeping a chosen grade and the undo history, session expiry that keeps unsent
grades, the rubric, "My labels", and an axe-core accessibility check of every page.
Screenshots go to tests/screenshots/ (calibrator-*.png).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
from browser_harness import LiveServer, screenshot, serious_axe_violations

from conftest import CHROMIUM
from mpctune.store import open_store

pytestmark = pytest.mark.browser

Page = Any
SIZES = {"desktop": {"width": 1440, "height": 900}, "phone": {"width": 390, "height": 844}}
PAGES = [
    *("grade", "compare", "labels", "jobs", "models", "controllers", "users", "campaigns"),
    "bench",
    "index",
]


@pytest.fixture(params=list(SIZES))
def sized(request: pytest.FixtureRequest, browser: Any) -> Iterator[Page]:
    """A fresh tab at 1440×900 or 390×844 (page.size_name says which)."""
    context = browser.new_context(viewport=SIZES[request.param])
    tab = context.new_page()
    tab.size_name = request.param
    tab.page_errors = []
    tab.on("pageerror", lambda err: tab.page_errors.append(str(err)))
    try:
        yield tab
    finally:
        context.close()


def new_calibrator(server: LiveServer, name: str) -> tuple[int, str]:
    store = open_store(server.database_url)
    try:
        user, token = store.users.create(f"{name}-{time.monotonic_ns()}", "calibrator")
    finally:
        store.close()
    return user.id, token


def sign_in(page: Page, server: LiveServer, token: str, next_page: str = "grade.html") -> None:
    page.goto(f"{server.base_url}/index.html?next={next_page}")
    page.fill("#token", token)
    page.click("#signin-button")
    page.wait_for_selector("body[data-ready='true']", timeout=30_000)


def until(condition: Callable[[], bool], what: str, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")


def labels_of(server: LiveServer, user_id: int) -> dict[int, float]:
    store = open_store(server.database_url)
    try:
        return {x.trajectory_id: x.grade for x in store.labels.list(user_id=user_id)}
    finally:
        store.close()


def shown(page: Page) -> int:
    return int(page.get_attribute("body", "data-trajectory-id"))


def wait_changed(page: Page, before: int) -> None:
    page.wait_for_function(
        f"() => document.body.dataset.trajectoryId !== '{before}'", timeout=10_000
    )


def front_trace(page: Page, plot: str, name: str) -> dict[str, Any] | None:
    found: dict[str, Any] | None = page.evaluate(
        """([plot, name]) => {
          const div = document.querySelector(`.buffer.front [data-plot='${plot}']`);
          const d = (div.data || []).find((t) => t.name === name);
          return d ? { x: d.x, y: d.y, text: d.text } : null;
        }""",
        [plot, name],
    )
    return found


def test_grade_plot_draws_the_feature_codes_band(sized: Page, live_server: LiveServer) -> None:
    _, token = new_calibrator(live_server, "band")
    sign_in(sized, live_server, token)
    tid = shown(sized)
    item = httpx.get(
        f"{live_server.base_url}/api/v1/labelling/trajectories/{tid}",
        headers={"Authorization": f"Bearer {token}"},
    ).json()
    for plot, band in zip(("y1", "y2"), item["settling"], strict=True):
        final = front_trace(sized, plot, "final value")
        assert final is not None
        assert final["y"] == [pytest.approx(band["centre"], abs=1e-12)] * 2
        shapes = sized.evaluate(
            f"document.querySelector(\".buffer.front [data-plot='{plot}']\").layout.shapes"
        )
        edges = sorted(s["y0"] for s in shapes if s["type"] == "line")
        half = band["half_width"]
        assert edges == [pytest.approx(band["centre"] - half), pytest.approx(band["centre"] + half)]
        error = front_trace(sized, plot, "steady-state error")
        assert (error is not None) == (band["steady_state_error"] > 0)
    screenshot(sized, f"calibrator-grade-{sized.size_name}")
    assert not sized.page_errors


def test_no_page_is_wider_than_the_screen(sized: Page, live_server: LiveServer) -> None:
    store = open_store(live_server.database_url)
    admin = store.users.by_token(live_server.users.admin)
    store.close()
    assert admin is not None
    sign_in(sized, live_server, live_server.users.admin, "jobs.html")
    for name in PAGES:
        sized.goto(f"{live_server.base_url}/{name}.html")
        if name != "index":
            sized.wait_for_selector("body[data-ready='true']", timeout=30_000)
        sized.wait_for_timeout(300)  # plots resize after the first frame
        width, inner = sized.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
        assert width <= inner, f"{name}.html is {width - inner} px wider than {inner} px"
        header = sized.evaluate(
            "(() => { const r = document.querySelector('header.top').getBoundingClientRect();"
            " return [r.right, ...[...document.querySelectorAll('#nav a, #nav button')]"
            ".map((e) => e.getBoundingClientRect().right)]; })()"
        )
        assert max(header) <= inner + 0.5, f"{name}.html: the navigation runs off the header"
        if sized.size_name == "phone":
            screenshot(sized, f"calibrator-{name}-phone")
    if sized.size_name == "desktop":  # and on a large monitor
        sized.set_viewport_size({"width": 1920, "height": 1080})
        for name in ["grade", "compare", "labels"]:
            sized.goto(f"{live_server.base_url}/{name}.html")
            sized.wait_for_selector("body[data-ready='true']", timeout=30_000)
            width, inner = sized.evaluate(
                "[document.documentElement.scrollWidth, window.innerWidth]"
            )
            assert width <= inner == 1920, f"{name}.html at 1920 px"
    assert not sized.page_errors


def test_enter_on_skip_and_digits_in_the_filter(sized: Page, live_server: LiveServer) -> None:
    uid, token = new_calibrator(live_server, "keys")
    sign_in(sized, live_server, token)
    sized.evaluate("window.__notReloaded = true")
    first = shown(sized)
    sized.keyboard.press("6")  # a grade is chosen ...
    sized.focus("#skip")
    sized.keyboard.press("Enter")  # ... but Enter on the focused Skip button skips
    wait_changed(sized, first)
    sized.wait_for_selector(f"#status:has-text('Skipped #{first}')", timeout=10_000)
    time.sleep(0.5)
    assert labels_of(live_server, uid) == {}, "Enter on Skip must not submit the grade"
    second = shown(sized)
    sized.focus("#region")
    for digit in "37":
        sized.keyboard.press(digit)
    time.sleep(0.5)
    assert sized.evaluate("window.__notReloaded === true"), "typing in the filter reloaded"
    assert sized.input_value("#region") == ""
    assert sized.inner_text("#grade-value") == "–"
    assert shown(sized) == second
    # Choosing a region applies in place (no reload) and serves that region.
    sized.select_option("#region", "3")
    sized.wait_for_function("() => document.body.dataset.trajectoryId !== undefined")
    until(lambda: "region 3" in sized.inner_text("#meta"), "a region-3 response")
    assert sized.evaluate("window.__notReloaded === true")
    assert "region=3" in sized.url


def test_reload_keeps_the_chosen_grade_and_the_undo_history(
    sized: Page, live_server: LiveServer
) -> None:
    uid, token = new_calibrator(live_server, "reload")
    sign_in(sized, live_server, token)
    first = shown(sized)
    sized.keyboard.press("7")
    sized.keyboard.press("Enter")
    wait_changed(sized, first)
    until(lambda: labels_of(live_server, uid) == {first: 7.0}, "the first grade stored")
    second = shown(sized)
    sized.keyboard.press("4")  # chosen, not sent
    sized.reload()
    sized.wait_for_selector("body[data-ready='true']", timeout=30_000)
    assert shown(sized) == second
    assert sized.inner_text("#grade-value") == "4"
    assert labels_of(live_server, uid) == {first: 7.0}
    sized.keyboard.press("u")  # the history survived: undo the grade sent before the reload
    sized.wait_for_function(
        f"() => document.body.dataset.trajectoryId === '{first}'", timeout=10_000
    )
    until(lambda: labels_of(live_server, uid) == {}, "the undone label deleted")
    assert sized.inner_text("#grade-value") == "7"
    screenshot(sized, f"calibrator-reload-{sized.size_name}")


def test_session_expiry_keeps_grades_and_resumes(sized: Page, live_server: LiveServer) -> None:
    uid, token = new_calibrator(live_server, "expiry")
    sign_in(sized, live_server, token)

    def refuse(route: Any) -> None:
        body = {"error": "unauthorized", "detail": "token expired"}
        route.fulfill(status=401, content_type="application/json", body=json.dumps(body))

    sized.route("**/api/v1/**", refuse)  # from now on the token is refused
    # Frames 0.4 s apart: the move to the next response is still under way when the refused
    # POST comes back (the race a busy machine produces now and then, made certain).
    slow_frames = "(cb) => setTimeout(() => cb(performance.now()), 400)"
    sized.evaluate(f"() => {{ window.requestAnimationFrame = {slow_frames}; }}")
    graded = [shown(sized)]
    sized.keyboard.press("8")
    sized.keyboard.press("Enter")
    sized.wait_for_selector("#session-expired", timeout=10_000)
    stuck = shown(sized)
    for key in ["5", "Enter", "3", "Enter"]:
        sized.keyboard.press(key)
    time.sleep(0.5)
    assert shown(sized) == stuck, "the page moved on with an expired session"
    assert sized.locator("#errors .error").count() == 1, "error boxes stacked"
    assert "1 grade(s) waiting" in sized.inner_text("#session-expired")
    sized.reload()  # the queue is persisted
    sized.wait_for_selector("#session-expired", timeout=30_000)
    assert sized.locator("#errors .error").count() == 1
    screenshot(sized, f"calibrator-expired-{sized.size_name}")
    sized.unroute("**/api/v1/**")
    sized.fill("#resignin-token", token)
    sized.click("#resignin-form button[type='submit']")
    sized.wait_for_selector("#session-expired", state="detached", timeout=10_000)
    until(lambda: labels_of(live_server, uid) == {graded[0]: 8.0}, "the queued grade sent")
    current = shown(sized)
    sized.keyboard.press("2")
    sized.keyboard.press("Enter")
    wait_changed(sized, current)
    until(lambda: len(labels_of(live_server, uid)) == 2, "grading resumed")


def test_two_sessions_of_one_calibrator_get_different_items(
    browser: Any, live_server: LiveServer
) -> None:
    """Two browsers signed in as one calibrator: every response either shows (on screen or
    drawn ahead) is leased to it, so the other never gets it and no grade is refused."""
    uid, token = new_calibrator(live_server, "tabs")
    contexts = [browser.new_context(viewport=SIZES["desktop"]) for _ in range(2)]
    try:
        tabs = [context.new_page() for context in contexts]
        for tab in tabs:
            sign_in(tab, live_server, token)
        seen: list[list[int]] = [[shown(tab)] for tab in tabs]
        for round_ in range(3):
            for tab, ids in zip(tabs, seen, strict=True):
                tab.keyboard.press(str(4 + round_))
                tab.keyboard.press("Enter")
                wait_changed(tab, ids[-1])
                ids.append(shown(tab))
        everything = seen[0] + seen[1]
        assert len(set(everything)) == len(everything), seen
        until(lambda: len(labels_of(live_server, uid)) == 6, "six grades stored")
        assert set(labels_of(live_server, uid)) == set(seen[0][:3] + seen[1][:3])
        for i, tab in enumerate(tabs):
            assert tab.locator("#errors .error").count() == 0, tab.inner_text("#errors")
            screenshot(tab, f"calibrator-two-sessions-{i + 1}")
    finally:
        for context in contexts:
            context.close()


def test_serve_prints_the_address_to_open(live_server: LiveServer) -> None:
    """``mpctune serve`` (what ``make serve`` runs) says where to point the browser, even at
    log level warning (the live server runs at it)."""
    assert f"open {live_server.base_url}/ in a browser" in live_server.log.read_text()


def test_users_page_changes_take_effect_at_once(page: Page, live_server: LiveServer) -> None:
    """An admin creates a user, changes their role, rotates, disables, re-enables and revokes
    their token on the Users page; the API honours each change on the very next request."""
    api = f"{live_server.base_url}/api/v1"

    def me(token: str) -> httpx.Response:
        return httpx.get(f"{api}/me", headers={"Authorization": f"Bearer {token}"})

    def workers(token: str) -> int:  # an engineer's route
        return httpx.get(f"{api}/workers", headers={"Authorization": f"Bearer {token}"}).status_code

    def done(text: str) -> None:
        page.wait_for_selector(f"#user-status:has-text('{text}')", timeout=10_000)

    sign_in(page, live_server, live_server.users.admin, "users.html")
    name = f"ops-{time.monotonic_ns()}"
    page.fill("#u-name", name)
    page.select_option("#u-role", "calibrator")
    page.click("#user-form button[type='submit']")
    page.wait_for_selector("#new-token:not([hidden])")
    token = page.inner_text("#new-token-value").strip()
    who = me(token).json()
    assert who["name"] == name and who["role"] == "calibrator" and workers(token) == 403
    row = f"#users-body tr[data-user-id='{who['id']}']"
    page.select_option(f"{row} select[data-action='role']", "engineer")
    done(f"{name} is now engineer")
    assert me(token).json()["role"] == "engineer" and workers(token) == 200
    page.click(f"{row} button[data-action='rotate']")
    done(f"new token issued for {name}")
    rotated = page.inner_text("#new-token-value").strip()
    assert rotated != token and me(token).status_code == 401 and me(rotated).status_code == 200
    page.click(f"{row} button[data-action='disable']")
    done(f"{name} disabled")
    assert me(rotated).status_code == 401
    assert "disabled" in page.inner_text(row)
    screenshot(page, "users-disabled")
    page.click(f"{row} button[data-action='enable']")
    done(f"{name} enabled")
    assert me(rotated).status_code == 200
    page.click(f"{row} button[data-action='revoke']")
    done(f"token of {name} revoked")
    assert me(rotated).status_code == 401
    assert page.locator("#errors .error").count() == 0
    screenshot(page, "users")
    assert page.page_errors == []


def test_rubric_on_first_use_and_under_question_mark(sized: Page, live_server: LiveServer) -> None:
    _, token = new_calibrator(live_server, "rubric")
    sign_in(sized, live_server, token)
    assert sized.get_attribute("body", "data-rubric") == "first-use"
    assert sized.locator("#rubric-card").get_attribute("open") is not None
    assert "Ideal" in sized.inner_text("#rubric-body")
    sized.reload()
    sized.wait_for_selector("body[data-ready='true']")
    assert sized.locator("#rubric-card").get_attribute("open") is None  # seen once
    sized.keyboard.press("?")
    assert sized.locator("#help-rubric").is_visible()
    assert "EGR rate" in sized.inner_text("#help-rubric")
    screenshot(sized, f"calibrator-rubric-{sized.size_name}")


def test_admin_edits_the_rubric(page: Page, live_server: LiveServer) -> None:
    sign_in(page, live_server, live_server.users.admin, "grade.html")
    page.keyboard.press("?")
    page.click("#rubric-edit")
    box = "#help-rubric [data-output='egr'] [data-grade='5']"
    page.fill(box, "EGR five: overshoot about 15 %, settled by 2.5 s.")
    page.click("#rubric-edit")
    page.wait_for_selector("#help-rubric:has-text('EGR five')", timeout=10_000)
    got = httpx.get(
        f"{live_server.base_url}/api/v1/rubric",
        headers={"Authorization": f"Bearer {live_server.users.calibrator}"},
    ).json()
    assert got["egr"]["5"] == "EGR five: overshoot about 15 %, settled by 2.5 s."


def test_my_labels_regrade_and_undo_survive_reload(sized: Page, live_server: LiveServer) -> None:
    uid, token = new_calibrator(live_server, "mine")
    sign_in(sized, live_server, token)
    graded = []
    for key in ["3", "6", "9"]:
        before = shown(sized)
        graded.append(before)
        sized.keyboard.press(key)
        sized.keyboard.press("Enter")
        wait_changed(sized, before)
    until(lambda: len(labels_of(live_server, uid)) == 3, "three labels")
    sized.goto(f"{live_server.base_url}/labels.html")
    sized.wait_for_selector("body[data-thumbnails='true']", timeout=30_000)
    order = [
        int(x)
        for x in sized.eval_on_selector_all(
            ".label-card", "(cards) => cards.map((c) => c.dataset.trajectoryId)"
        )
    ]
    assert order == graded[::-1], "newest first"
    newest = sized.locator(f".label-card[data-trajectory-id='{graded[2]}']")
    newest.locator(".regrade-input").fill("7.5")
    newest.locator(".regrade").click()
    until(lambda: labels_of(live_server, uid).get(graded[2]) == 7.5, "the re-grade stored")
    oldest = sized.locator(f".label-card[data-trajectory-id='{graded[0]}']")
    oldest.locator(".undo").click()
    until(lambda: graded[0] not in labels_of(live_server, uid), "the undo stored")
    screenshot(sized, f"calibrator-labels-{sized.size_name}")
    sized.reload()
    sized.wait_for_selector("body[data-ready='true']")
    cards = sized.eval_on_selector_all(
        ".label-card", "(cs) => cs.map((c) => [c.dataset.trajectoryId, c.innerText])"
    )
    assert [int(c[0]) for c in cards] == [graded[2], graded[1]]
    assert cards[0][1].startswith("7.5")
    assert labels_of(live_server, uid) == {graded[1]: 6.0, graded[2]: 7.5}


def test_no_serious_accessibility_violations(sized: Page, live_server: LiveServer) -> None:
    """axe-core (npm, installed by `make axe`) injected into every page."""
    assert CHROMIUM.exists()
    sign_in(sized, live_server, live_server.users.admin, "jobs.html")
    found: dict[str, list[str]] = {}
    for name in PAGES:
        sized.goto(f"{live_server.base_url}/{name}.html")
        if name != "index":
            sized.wait_for_selector("body[data-ready='true']", timeout=30_000)
        result = serious_axe_violations(sized)
        if result:
            found[name] = result
    assert not found, f"serious/critical axe violations: {found}"


def comparisons_of(server: LiveServer, user_id: int) -> list[Any]:
    store = open_store(server.database_url)
    try:
        return store.comparisons.list(user_id=user_id)
    finally:
        store.close()


def test_compare_overlay_verdicts_background_posts_and_fresh_pairs(
    sized: Page, live_server: LiveServer
) -> None:
    uid, token = new_calibrator(live_server, "compare")
    sign_in(sized, live_server, token, "compare.html")
    tops = sized.evaluate(
        "['a1', 'b1', 'a2', 'b2'].map((p) => document.querySelector("
        "`.buffer.front [data-plot='${p}']`).getBoundingClientRect().top)"
    )
    assert abs(tops[0] - tops[1]) < 1 and abs(tops[2] - tops[3]) < 1, f"misaligned: {tops}"
    screenshot(sized, f"calibrator-compare-{sized.size_name}")

    def slow(route: Any) -> None:
        time.sleep(1.0)  # the POST is slow: the page must not wait for it
        route.continue_()

    sized.route("**/api/v1/comparisons", slow)
    shown_pairs = [sized.get_attribute("body", "data-pair")]
    sized.wait_for_selector("body[data-drawn-ahead]", timeout=10_000)
    sized.keyboard.press("1")  # boost: A better
    sized.keyboard.press("6")  # EGR: B better
    assert sized.get_attribute("[data-verdict='boost'][data-value='a']", "aria-pressed") == "true"
    sized.keyboard.press("ArrowLeft")
    sized.wait_for_function(
        f"() => document.body.dataset.pair !== '{shown_pairs[0]}'", timeout=10_000
    )
    assert float(sized.get_attribute("body", "data-choice-ms")) < 500  # POST still running
    sized.unroute("**/api/v1/comparisons")
    until(lambda: len(comparisons_of(live_server, uid)) == 1, "the comparison stored")
    first = comparisons_of(live_server, uid)[0]
    assert first.outcome.value == "a" and first.verdicts == {"boost": "a", "egr": "b"}
    for key in ["ArrowRight", "=", "ArrowLeft", "ArrowRight", "=", "ArrowLeft"]:
        current = sized.get_attribute("body", "data-pair")
        shown_pairs.append(current)
        sized.keyboard.press(key)
        sized.wait_for_function(f"() => document.body.dataset.pair !== '{current}'", timeout=10_000)
    until(lambda: len(comparisons_of(live_server, uid)) == 7, "seven comparisons stored")
    stored = comparisons_of(live_server, uid)
    keys = [tuple(sorted((c.a_id, c.b_id))) for c in stored]
    assert len(set(keys)) == len(keys), "a pair was served twice"
    side_a = [c.a_id for c in stored]
    assert len(set(side_a)) == len(side_a), f"side A repeats a trajectory: {side_a}"
    assert [c.verdicts for c in stored[1:]] == [None] * 6
    sized.keyboard.press("o")
    sized.wait_for_function("() => document.body.dataset.view === 'overlay'")
    sized.wait_for_timeout(500)
    names = sized.evaluate(
        "document.querySelector(\".buffer.front [data-plot='o1']\").data.map((d) => d.name)"
    )
    a, b = sized.get_attribute("body", "data-pair").split(",")
    assert f"A #{a}" in names and f"B #{b}" in names
    assert sized.locator(".buffer.front [data-plot='a1']").is_hidden()
    screenshot(sized, f"calibrator-compare-overlay-{sized.size_name}")
    width, inner = sized.evaluate("[document.documentElement.scrollWidth, window.innerWidth]")
    assert width <= inner


def test_jobs_page_names_a_worker_that_is_warming_up(page: Page, live_server: LiveServer) -> None:
    store = open_store(live_server.database_url)
    try:
        store.workers.beat("cold-w9", hostname="elsewhere", pid=99)  # alive, not ready yet
    finally:
        store.close()
    sign_in(page, live_server, live_server.users.engineer, "jobs.html")
    status = page.wait_for_selector("#workers-status:has-text('cold-w9')", timeout=20_000)
    assert "cold-w9: warming up" in status.inner_text()
    assert int(page.get_attribute("#workers-status", "data-warming")) >= 1
    screenshot(page, "calibrator-jobs-warming-up")


def test_a_calibrator_on_an_engineer_page_reads_a_sentence(
    page: Page, live_server: LiveServer
) -> None:
    _, token = new_calibrator(live_server, "nosy")
    sign_in(page, live_server, token)
    page.goto(f"{live_server.base_url}/models.html")
    text = page.wait_for_selector("#errors .error", timeout=10_000).inner_text()
    assert "needs the engineer role; you are signed in as calibrator" in text
    assert ".js:" not in text, "a stack trace is shown"
