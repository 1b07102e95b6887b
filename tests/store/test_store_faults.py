"""The SQLite connection-drop emulation of the fault suite, and retries over it."""

from __future__ import annotations

from pathlib import Path

import pytest

from mpctune.store import open_store
from mpctune.store.database import TransientStoreError, retry_transient
from mpctune.store.faults import ConnectionDrops


def test_a_drop_fails_each_open_connection_once_then_reconnects(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 'a.db'}")
    drops = ConnectionDrops(store.database.engine)
    user, _ = store.users.create("ada", "admin")
    drops.drop()
    with pytest.raises(TransientStoreError, match="database unavailable"):
        store.users.get(user.id)
    assert store.users.get(user.id) == user  # the next checkout works, as after a reconnect
    drops.drop()
    drops.drop()  # two drops before any statement cut the same connections once
    assert retry_transient(lambda: store.users.get(user.id), sleep=lambda _: None) == user
    assert (drops.drops, drops.failed) == (3, 2)
    drops.remove()
    store.close()
