"""Fixtures of the browser tests: a live ``mpctune serve`` on loopback and headless Chromium.

The server runs as its own process (:class:`mpctune.demo.server.LocalService`: API, frontend
and two local workers) on a temporary SQLite database seeded through the store API.
Chromium is Debian's ``/usr/bin/chromium`` (``make browser`` installs it); without it every
browser test is skipped with that message.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from mpctune.demo.server import LocalService

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
VIEWPORT = {"width": 1280, "height": 800}
STARTUP_TIMEOUT_S = 90.0
WORKERS = 2  # the tune job's 12 region tasks run two at a time

sys.path.insert(0, str(Path(__file__).resolve().parent))
from browser_harness import LiveServer, screenshot  # noqa: E402
from browser_seeding import seed_browser_data  # noqa: E402


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """``mpctune serve --workers 2`` on a free loopback port over a fresh seeded SQLite file."""
    from mpctune.store import open_store

    root = tmp_path_factory.mktemp("browser-server")
    database_url = f"sqlite:///{root / 'app.db'}"
    store = open_store(database_url)
    users = seed_browser_data(store, n_trajectories=24, n_synthetic_labels=16)
    store.close()
    service = LocalService(
        root,
        workers=WORKERS,
        database_url=database_url,
        env={"MPCTUNE_CACHE_DIR": str(root / "cache")},
        startup_timeout_s=STARTUP_TIMEOUT_S,
    )
    with service:
        yield LiveServer(service.base_url, database_url, users, service.log)


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    """Headless Debian Chromium driven by Playwright (sync API)."""
    if not CHROMIUM.exists():
        pytest.skip(f"{CHROMIUM} is missing: run `make browser` (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        instance = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            yield instance
        finally:
            instance.close()


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """Keep each phase's report on the item, so fixtures can tell a failed test."""
    report = yield
    setattr(item, f"report_{report.when}", report)
    return report


@pytest.fixture
def page(browser: object, request: pytest.FixtureRequest) -> Iterator[object]:
    """A fresh tab at 1280×800 recording uncaught page errors; screenshot kept on failure."""
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)  # type: ignore[attr-defined]
    tab = context.new_page()
    tab.page_errors = []
    tab.on("pageerror", lambda err: tab.page_errors.append(str(err)))
    try:
        yield tab
    finally:
        report = getattr(request.node, "report_call", None)
        if report is not None and report.failed:
            screenshot(tab, f"failed-{request.node.name}")
        context.close()
