"""The worker heartbeat beats from start-up on, but takes no one over before DBOS is up."""

from __future__ import annotations

import time
from datetime import timedelta

import pytest
from sqlalchemy import update

from mpctune.jobs.worker import Heartbeat
from mpctune.store import Store
from mpctune.store.models import Worker, utcnow


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_beats_during_warm_up_without_taking_over(store: Store) -> None:
    store.workers.beat("dead", hostname="h", pid=1)
    with store.session() as s:
        s.execute(
            update(Worker)
            .where(Worker.executor_id == "dead")
            .values(last_seen=utcnow() - timedelta(minutes=5))
        )
    beat = Heartbeat(store, "me", heartbeat_s=0.05, stale_s=0.15)
    beat.start()
    try:
        first = {w.executor_id: w.last_seen for w in store.workers.list()}["me"]
        time.sleep(0.5)
        seen = {w.executor_id: w for w in store.workers.list()}
    finally:
        beat.stop()
    assert seen["me"].last_seen > first  # beating on the thread
    assert seen["dead"].claimed_by is None  # not claimed: takeover is not enabled yet
