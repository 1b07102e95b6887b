"""The worker heartbeat beats from start-up on, but takes no one over before DBOS is up."""

from __future__ import annotations

import time
from datetime import timedelta
from pathlib import Path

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


def test_default_slots_are_unique_while_held_and_free_again_after(tmp_path: Path) -> None:
    import subprocess
    import sys

    from mpctune.jobs.worker import claim_slot

    assert claim_slot(0, lock_dir=tmp_path) == 0
    assert claim_slot(0, lock_dir=tmp_path) == 1  # slot 0 is held: the next free one
    # Another process sees both taken; once it exits (kill -9 included) its slot is free.
    code = (
        "import sys; from pathlib import Path; from mpctune.jobs.worker import claim_slot;"
        f"print(claim_slot(0, lock_dir=Path({str(tmp_path)!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "2"
    again = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert again.stdout.strip() == "2"  # the first one's slot was released at its exit


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_a_connection_dropped_as_the_worker_turns_ready_is_retried(store: Store) -> None:
    from mpctune.jobs.worker import announce_ready
    from mpctune.store.faults import ConnectionDrops

    store.workers.beat("me", hostname="h", pid=1)  # a pooled connection, then it drops
    drops = ConnectionDrops(store.database.engine)
    drops.drop()
    try:
        announce_ready(store, "me")
    finally:
        drops.remove()
    assert drops.failed == 1  # the drop struck, and the retry went through
    (me,) = store.workers.list()
    assert me.ready_at is not None
