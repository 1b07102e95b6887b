"""``mpctune serve`` / ``mpctune worker`` wiring and the local-worker supervisor's backoff."""

from __future__ import annotations

import time

from typer.testing import CliRunner

from mpctune.cli import app
from mpctune.cli.service import LocalWorkers


def test_serve_and_worker_are_registered_with_their_options() -> None:
    runner = CliRunner()
    serve = runner.invoke(app, ["serve", "--help"])
    assert serve.exit_code == 0
    for option in ("--host", "--port", "--workers", "--no-worker", "--seed-demo"):
        assert option in serve.output
    worker = runner.invoke(app, ["worker", "--help"])
    assert worker.exit_code == 0
    for option in ("--slot", "--executor-id", "--adopt"):
        assert option in worker.output


def test_a_crashing_worker_is_restarted_with_growing_delays() -> None:
    workers = LocalWorkers(1, "warning")
    now = time.monotonic()
    workers._started[0] = now  # it has just started ... and died at once
    assert workers._restart_due(0)  # the first restart is immediate
    workers._started[0] = now
    assert not workers._restart_due(0)  # died again within 1 s: wait
    workers._started[0] = now - 1.5
    assert workers._restart_due(0)  # 1 s later it may go; the next wait is 2 s
    workers._started[0] = now - 1.5
    assert not workers._restart_due(0)
    workers._started[0] = now - 120.0  # one that ran for minutes restarts at once
    assert workers._restart_due(0)
