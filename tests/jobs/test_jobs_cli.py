"""``mpctune serve`` / ``mpctune worker`` wiring and the local-worker supervisor's backoff."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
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


def test_user_commands_rotate_revoke_disable_and_change_role(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mpctune.settings import get_settings
    from mpctune.store import open_store

    url = f"sqlite:///{tmp_path / 'cli.db'}"
    monkeypatch.setenv("MPCTUNE_DATABASE_URL", url)
    get_settings.cache_clear()
    runner = CliRunner()
    try:
        created = runner.invoke(app, ["user", "create", "ada", "--role", "engineer"])
        assert created.exit_code == 0, created.output
        first = created.stdout.strip().splitlines()[-1]
        store = open_store(url)
        assert store.users.by_token(first) is not None
        rotated = runner.invoke(app, ["user", "rotate", "ada"])
        second = rotated.stdout.strip().splitlines()[-1]
        assert store.users.by_token(first) is None and store.users.by_token(second) is not None
        assert runner.invoke(app, ["user", "role", "ada", "admin"]).exit_code == 0
        assert store.users.list()[0].role.value == "admin"
        assert runner.invoke(app, ["user", "disable", "ada"]).exit_code == 1  # last admin
        assert runner.invoke(app, ["user", "role", "ada", "engineer"]).exit_code == 1
        runner.invoke(app, ["user", "create", "root", "--role", "admin"])
        assert runner.invoke(app, ["user", "disable", "ada"]).exit_code == 0
        assert store.users.by_token(second) is None
        assert "\tdisabled\t" in runner.invoke(app, ["user", "list"]).stdout
        assert runner.invoke(app, ["user", "enable", "ada"]).exit_code == 0
        assert runner.invoke(app, ["user", "revoke", "ada"]).exit_code == 0
        assert store.users.by_token(second) is None
        missing = runner.invoke(app, ["user", "rotate", "nobody"])
        assert missing.exit_code == 1 and "no user 'nobody'" in missing.output
        store.close()
    finally:
        get_settings.cache_clear()
