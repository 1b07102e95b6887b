"""Browser latencies in headless Chromium: Enter → next response, a Compare choice, an undo.

A fresh SQLite database is seeded (the browser tests' analytic step responses with their
features, 72 of them) and ``mpctune serve --no-worker`` started on a free loopback port.
Debian's ``/usr/bin/chromium`` (Playwright) signs in as a calibrator, at 1440×900, and:

- grades ``2 × ACTIONS`` responses with a digit + Enter, each after the next one was drawn ahead
  (a calibrator's reading time); the figure is the page's own ``mpctune:rendered`` ``ms``:
  key press → the frame that shows the next response;
- after each grade, undoes it with U (the slip a calibrator corrects at once) and grades it
  again; the figure is key press (timestamped in the page) → the frame that shows the undone
  response again (the DELETE /labels runs behind; the response is still drawn in a buffer);
- compares ``ACTIONS`` pairs with ←/→/=, each after the next pair was drawn ahead; the
  figure is the page's ``data-choice-ms`` (key → next pair on screen; the POST runs behind).

Medians over the actions.  Last line:
``browser enter_to_next_ms=<median> compare_choice_ms=<median> undo_ms=<median>``.
Targets: ≤ 50, ≤ 50 and ≤ 100 ms.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

ACTIONS = 24
CHROMIUM = "/usr/bin/chromium"
VIEWPORT: Any = {"width": 1440, "height": 900}
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "browser"))


def _sign_in(page: Any, base: str, token: str, target: str) -> None:
    page.goto(f"{base}/index.html?next={target}")
    page.fill("#token", token)
    page.click("#signin-button")
    page.wait_for_selector("body[data-ready='true']", timeout=60_000)


def _grade(page: Any) -> tuple[list[float], list[float]]:
    page.evaluate(
        "window.__renders = [];"
        "window.addEventListener('mpctune:rendered', (e) => window.__renders.push(e.detail.ms));"
        "document.addEventListener('keydown', (e) => { if (e.key === 'u') window.__undoAt ="
        " performance.now(); }, true);"
    )
    undo: list[float] = []

    def grade(digit: str) -> str:
        page.wait_for_function("() => document.body.dataset.drawnAhead !== undefined")
        before = page.get_attribute("body", "data-trajectory-id")
        page.keyboard.press(digit)
        page.keyboard.press("Enter")
        page.wait_for_function(f"() => document.body.dataset.trajectoryId !== '{before}'")
        return str(before)

    for i in range(ACTIONS):
        graded = grade(str(i % 10))
        page.wait_for_timeout(300)  # the calibrator notices the slip; the POST has landed
        page.keyboard.press("u")
        page.wait_for_function(f"() => document.body.dataset.trajectoryId === '{graded}'")
        page.wait_for_function("() => Number(document.body.dataset.renderedAt) > window.__undoAt")
        undo.append(page.evaluate("Number(document.body.dataset.renderedAt) - window.__undoAt"))
        grade(str((i + 3) % 10))  # grade it again, as meant
    return list(page.evaluate("window.__renders")), undo


def _compare(page: Any) -> list[float]:
    out: list[float] = []
    for i in range(ACTIONS):
        page.wait_for_selector("body[data-drawn-ahead]", timeout=30_000)
        before = page.get_attribute("body", "data-pair")
        page.keyboard.press(["ArrowLeft", "ArrowRight", "="][i % 3])
        page.wait_for_function(f"() => document.body.dataset.pair !== '{before}'")
        out.append(float(page.get_attribute("body", "data-choice-ms")))
    return out


def main() -> None:
    from browser_seeding import seed_browser_data
    from playwright.sync_api import sync_playwright

    from mpctune.demo.server import LocalService
    from mpctune.store import open_store

    with tempfile.TemporaryDirectory(prefix="mpctune-bench-browser-") as work:
        url = f"sqlite:///{Path(work) / 'app.db'}"
        store = open_store(url)
        users = seed_browser_data(store, n_trajectories=72, n_synthetic_labels=16)
        _, compare_token = store.users.create("bench-compare", "calibrator")
        store.close()
        env = {"MPCTUNE_CACHE_DIR": str(Path(work) / "cache")}
        with (
            LocalService(Path(work), workers=0, database_url=url, env=env) as service,
            sync_playwright() as pw,
        ):
            browser = pw.chromium.launch(
                executable_path=CHROMIUM, args=["--no-sandbox", "--disable-gpu"]
            )
            page = browser.new_context(viewport=VIEWPORT).new_page()
            _sign_in(page, service.base_url, users.calibrator, "grade.html")
            enter, undo = _grade(page)
            page = browser.new_context(viewport=VIEWPORT).new_page()
            _sign_in(page, service.base_url, compare_token, "compare.html")
            compare = _compare(page)
            browser.close()
    for name, values in (("enter_to_next", enter), ("compare_choice", compare), ("undo", undo)):
        print(
            f"{name}: n={len(values)} median={statistics.median(values):.1f} ms "
            f"max={max(values):.1f} ms"
        )
    print(
        f"browser enter_to_next_ms={statistics.median(enter):.1f} "
        f"compare_choice_ms={statistics.median(compare):.1f} undo_ms={statistics.median(undo):.1f}"
    )


if __name__ == "__main__":
    main()
