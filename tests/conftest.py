"""Shared pytest configuration and database fixtures.

Importable without any database: SQLAlchemy and the store are imported inside the fixtures.

Database fixtures (storage/API contract tests run over both backends):

- ``postgres_url`` (session): a fresh PostgreSQL database with a random name, created
  through the ``test`` database at ``MPCTUNE_TEST_POSTGRES_URL`` (default
  ``postgresql+psycopg://postgres@127.0.0.1:5432/test``) and dropped at the end. Skipped
  when the server is unreachable, except under CI (``CI=true``), where that fails.
- ``store_url`` (parametrised ``sqlite`` / ``postgresql``): an empty, migrated database
  for one test — a new SQLite file, or the session's PostgreSQL database wiped clean.
- ``store``: an opened :class:`mpctune.store.Store` on ``store_url``.
- ``make_trajectory``: a factory of small valid trajectories to store.

CI fails, not skips (``CI=true``): a test that needs PostgreSQL, Chromium or node and finds it
missing fails with a message naming what is missing (:func:`service_missing`; the
``browser`` fixture's and the node modules' own skips are turned into failures by
:func:`pytest_runtest_setup`).  Outside CI such a test is skipped with that message.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import pytest

if TYPE_CHECKING:
    from mpctune.store import Store

DEFAULT_POSTGRES_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"
#: Debian's Chromium, which tests/browser/conftest.py drives (``make browser`` installs it).
CHROMIUM = Path("/usr/bin/chromium")


def under_ci() -> bool:
    """Whether this run is CI's (``CI=true``, as CI sets it; ``1`` also counts)."""
    return os.environ.get("CI", "").strip().lower() in ("true", "1", "yes")


def service_missing(message: str) -> NoReturn:
    """Fail the test under CI, skip it elsewhere: a service or tool it needs is missing."""
    if under_ci():
        pytest.fail(f"CI=true and {message}", pytrace=False)
    pytest.skip(message)


@pytest.fixture(scope="session")
def require_service() -> Callable[[str], NoReturn]:
    """:func:`service_missing`, for fixtures in other conftest files."""
    return service_missing


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    """Under CI, fail (before their own skips) the tests whose browser or node is missing."""
    if not under_ci():
        return
    if "browser" in getattr(item, "fixturenames", ()) and not CHROMIUM.exists():
        service_missing(f"{CHROMIUM} is missing: run `make browser` (apt-get install chromium)")
    module = getattr(item, "module", None)
    if module is not None and "NODE" in vars(module) and module.NODE is None:
        service_missing("node is not installed (apt-get install nodejs)")


def _with_database(url: str, name: str) -> str:
    base, _, _ = url.rpartition("/")
    return f"{base}/{name}"


@pytest.fixture(scope="session")
def postgres_url() -> Iterator[str]:
    """URL of a fresh PostgreSQL database for this test session (dropped at the end)."""
    from sqlalchemy import create_engine, text
    from sqlalchemy.exc import OperationalError

    admin_url = os.environ.get("MPCTUNE_TEST_POSTGRES_URL", DEFAULT_POSTGRES_URL)
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    name = f"mpctune_test_{secrets.token_hex(6)}"
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    except OperationalError as exc:
        admin.dispose()
        service_missing(f"PostgreSQL at {admin_url} is unreachable: {exc}")
    try:
        yield _with_database(admin_url, name)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def _wipe(url: str) -> None:
    """Empty every application table of an (already migrated) PostgreSQL database.

    DELETE plus sequence restarts is an order of magnitude faster than TRUNCATE on tables
    this small.
    """
    from sqlalchemy import create_engine, text

    from mpctune.store.models import Base

    engine = create_engine(url)
    with engine.begin() as conn:
        for table in reversed(Base.metadata.sorted_tables):
            conn.execute(text(f'DELETE FROM "{table.name}"'))
        sequences = conn.execute(
            text("SELECT sequencename FROM pg_sequences WHERE schemaname = 'public'")
        ).scalars()
        for sequence in list(sequences):
            conn.execute(text(f'ALTER SEQUENCE "{sequence}" RESTART'))
        # Job ids restart at 1, so the DBOS workflows of earlier tests must go too.
        conn.execute(text("DROP SCHEMA IF EXISTS dbos CASCADE"))
    engine.dispose()


@pytest.fixture(params=["sqlite", "postgresql"])
def store_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """An empty database for one test, on each backend in turn."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'mpctune.db'}"
    url: str = request.getfixturevalue("postgres_url")
    from mpctune.store import open_store

    open_store(url).close()  # make sure the schema exists before wiping it
    _wipe(url)
    return url


@pytest.fixture
def store(store_url: str) -> Iterator[Store]:
    """An opened, migrated, empty store on each backend in turn."""
    from mpctune.store import open_store

    opened = open_store(store_url)
    yield opened
    opened.close()


def _make_trajectory(region: int = 0, *, n: int = 51, key: str | None = None, **kw: Any) -> Any:
    import numpy as np

    from mpctune.store import TrajectoryIn

    t = np.linspace(0.0, 5.0, n)
    rise = 1.0 - np.exp(-t / 0.4)
    y_norm = np.column_stack([rise, 0.9 * rise])
    y0 = np.array([120e3, 0.10])
    reference = np.array([150e3, 0.20])
    fields: dict[str, Any] = {
        "region": region,
        "source": "synthetic",
        "t": t,
        "y_norm": y_norm,
        "y_phys": y0 + y_norm * (reference - y0),
        "reference": reference,
        "y0": y0,
        "feature_set": "extended",
        "feature_version": 1,
        "features": np.linspace(0.0, 1.0, 10) + region,
        "key": key,
    }
    fields.update(kw)
    return TrajectoryIn(**fields)


@pytest.fixture
def make_trajectory() -> Any:
    """Factory of small valid :class:`mpctune.store.TrajectoryIn`:
    ``make_trajectory(region=0, *, n=51, key=None, **overrides)``."""
    return _make_trajectory
