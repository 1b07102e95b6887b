"""API fixtures: the app on a fresh store (SQLite and PostgreSQL) and a user of each role."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from mpctune.api import create_app
from mpctune.settings import Settings
from mpctune.store import Store


@dataclass
class Api:
    """A test client with one token per role."""

    client: TestClient
    store: Store
    tokens: dict[str, str]
    user_ids: dict[str, int]

    def auth(self, role: str) -> dict[str, str]:
        """Authorization header of the ``role`` user."""
        return {"Authorization": f"Bearer {self.tokens[role]}"}


@pytest.fixture
def api(store: Store, store_url: str, tmp_path: Path) -> Iterator[Api]:
    """The app with a calibrator, an engineer and an admin (and a second calibrator)."""
    settings = Settings(database_url=store_url, frontend_dir=tmp_path / "no-frontend")
    app = create_app(store=store, settings=settings)
    tokens, ids = {}, {}
    for name, role in (
        ("calibrator", "calibrator"),
        ("calibrator2", "calibrator"),
        ("engineer", "engineer"),
        ("admin", "admin"),
    ):
        user, token = store.users.create(name, role)
        tokens[name], ids[name] = token, user.id
    with TestClient(app) as client:
        yield Api(client=client, store=store, tokens=tokens, user_ids=ids)
    from mpctune.jobs.engine import close_job_queue_clients

    close_job_queue_clients()
