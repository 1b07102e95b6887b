"""Worker heartbeats and the one-winner claim of a dead worker, on SQLite and PostgreSQL."""

from __future__ import annotations

import threading
import time
from datetime import timedelta

from sqlalchemy import update

from mpctune.store import Store
from mpctune.store.models import Worker, utcnow
from mpctune.store.workers import is_alive


def _age(store: Store, executor_id: str, seconds: float) -> None:
    """Pretend ``executor_id`` was last heard of ``seconds`` ago."""
    with store.session() as s:
        s.execute(
            update(Worker)
            .where(Worker.executor_id == executor_id)
            .values(last_seen=utcnow() - timedelta(seconds=seconds))
        )


def test_beat_inserts_then_refreshes(store: Store) -> None:
    store.workers.beat("w0", hostname="h", pid=11)
    [first] = store.workers.list()
    assert (first.executor_id, first.hostname, first.pid, first.claimed_by) == ("w0", "h", 11, None)
    time.sleep(0.01)
    store.workers.beat("w0", hostname="h", pid=11)
    [again] = store.workers.list()
    assert again.last_seen > first.last_seen and again.started_at == first.started_at
    store.workers.beat("w0", hostname="h", pid=12)  # restarted under the same id
    [restarted] = store.workers.list()
    assert restarted.pid == 12 and restarted.started_at > first.started_at
    assert is_alive(restarted, stale_s=60)
    assert not is_alive(restarted, stale_s=60, now=restarted.last_seen + timedelta(seconds=61))


def test_only_stale_workers_are_claimed_and_only_once(store: Store) -> None:
    for name in ("live", "dead", "me"):
        store.workers.beat(name, hostname="h", pid=1)
    _age(store, "dead", 120)
    assert store.workers.claim_stale("me", stale_s=60) == ["dead"]
    assert store.workers.claim_stale("other", stale_s=60) == []  # claimed: fresh again
    [dead] = [w for w in store.workers.list() if w.executor_id == "dead"]
    assert dead.claimed_by == "me"
    assert not store.workers.remove("dead", claimed_by="other")
    assert store.workers.remove("dead", claimed_by="me")
    assert sorted(w.executor_id for w in store.workers.list()) == ["live", "me"]


def test_a_claimant_never_claims_itself(store: Store) -> None:
    store.workers.beat("me", hostname="h", pid=1)
    _age(store, "me", 120)
    assert store.workers.claim_stale("me", stale_s=60) == []


def test_concurrent_claimants_have_one_winner(store: Store) -> None:
    store.workers.beat("dead", hostname="h", pid=1)
    _age(store, "dead", 120)
    wins: list[list[str]] = []
    barrier = threading.Barrier(4)

    def claim(name: str) -> None:
        barrier.wait()
        wins.append(store.workers.claim_stale(name, stale_s=60))

    threads = [threading.Thread(target=claim, args=(f"c{i}",)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(len(w) for w in wins) == [0, 0, 0, 1]


def test_a_worker_coming_back_takes_its_row_back(store: Store) -> None:
    store.workers.beat("w0", hostname="h", pid=1)
    _age(store, "w0", 120)
    assert store.workers.claim_stale("heir", stale_s=60) == ["w0"]
    store.workers.beat("w0", hostname="h", pid=2)
    [w0] = store.workers.list()
    assert w0.claimed_by is None
    assert not store.workers.remove("w0", claimed_by="heir")  # the heir leaves it be
