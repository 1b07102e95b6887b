"""Alembic migrations: upgrade from empty, schema equals the models, round trip, concurrency."""

from __future__ import annotations

import threading

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from mpctune.store import open_store
from mpctune.store.database import create_store_engine, migrate
from mpctune.store.models import Base

APP_TABLES = {t.name for t in Base.metadata.sorted_tables}


def _tables(url: str) -> set[str]:
    engine = create_store_engine(url)
    try:
        return set(inspect(engine).get_table_names())
    finally:
        engine.dispose()


def test_upgrade_from_empty_creates_every_table(store_url: str) -> None:
    engine = create_store_engine(store_url)
    migrate(engine, "base", downgrade=True)  # PostgreSQL's session database is pre-migrated
    engine.dispose()
    assert not (_tables(store_url) & APP_TABLES)
    open_store(store_url).close()
    assert APP_TABLES | {"alembic_version"} <= _tables(store_url)


def test_migrated_schema_matches_models(store_url: str) -> None:
    open_store(store_url).close()
    engine = create_store_engine(store_url)
    with engine.connect() as conn:
        ctx = MigrationContext.configure(conn, opts={"compare_type": True})
        diff = compare_metadata(ctx, Base.metadata)
    engine.dispose()
    assert diff == []


def test_downgrade_then_upgrade_round_trip(store_url: str) -> None:
    store = open_store(store_url)
    store.users.create("before", "admin")
    store.close()
    engine = create_store_engine(store_url)
    migrate(engine, "base", downgrade=True)
    assert not (_tables(store_url) & APP_TABLES)
    migrate(engine, "head")
    engine.dispose()
    assert _tables(store_url) >= APP_TABLES
    reopened = open_store(store_url)
    assert reopened.users.list() == []
    user, token = reopened.users.create("after", "engineer")
    assert reopened.users.by_token(token) == user
    reopened.close()


@pytest.mark.parametrize("n_openers", [4])
def test_concurrent_open_migrates_once(store_url: str, n_openers: int) -> None:
    errors: list[BaseException] = []

    def open_and_close() -> None:
        try:
            open_store(store_url).close()
        except BaseException as exc:  # collected and asserted below
            errors.append(exc)

    threads = [threading.Thread(target=open_and_close) for _ in range(n_openers)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    assert _tables(store_url) >= APP_TABLES
