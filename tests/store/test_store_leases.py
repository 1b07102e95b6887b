"""Leases and one grade per person and response (issue 14), over SQLite and PostgreSQL.

Sessions of one calibrator get different responses; a response comes back once its lease
expires; a second grade is stored only for a repeated probe, a third never; the migration
keeps labels stored before it.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime, timedelta
from typing import Any

import pytest
from sqlalchemy import text

from mpctune import labelling
from mpctune.errors import ConflictError
from mpctune.store import Store, open_store
from mpctune.store.database import create_store_engine, migrate


def _pool(store: Store, make_trajectory: Any, n: int) -> list[int]:
    ids: list[int] = store.trajectories.add_many([make_trajectory(r % 12) for r in range(n)])
    return ids


def _next(store: Store, user_id: int, **kw: Any) -> labelling.NextItem:
    found = labelling.next_item(store, user_id=user_id, **kw)
    assert found is not None
    return found


def test_sessions_of_one_calibrator_get_different_items(store: Store, make_trajectory: Any) -> None:
    ids = _pool(store, make_trajectory, 4)
    cal, _ = store.users.create("cal", "calibrator")
    other, _ = store.users.create("other", "calibrator")
    first = _next(store, cal.id).trajectory.id
    second = _next(store, cal.id).trajectory.id
    assert first == ids[0] and second != first  # the first is leased to the first session
    assert _next(store, other.id).trajectory.id == first  # leases are per person
    later = datetime.now(UTC) + timedelta(seconds=labelling.LEASE_SECONDS + 1)
    assert _next(store, cal.id, now=later).trajectory.id == first  # expired: back in front
    # Everything leased to them: nothing to hand out until a lease ends.
    assert [_next(store, cal.id).trajectory.id for _ in range(2)] == ids[2:]
    assert labelling.next_item(store, user_id=cal.id) is None


def test_a_session_is_handed_back_what_it_holds_and_others_are_not(
    store: Store, make_trajectory: Any
) -> None:
    ids = _pool(store, make_trajectory, 3)
    cal, _ = store.users.create("cal", "calibrator")
    held = _next(store, cal.id, session="tab-a").trajectory.id
    assert held == ids[0]
    # A reload of tab A (its queue lost): the same response again, still leased to it.
    assert _next(store, cal.id, session="tab-a").trajectory.id == held
    assert _next(store, cal.id, session="tab-a", exclude=[held]).trajectory.id == ids[1]
    # Tab B, and a client naming no session, never get what tab A holds.
    assert _next(store, cal.id, session="tab-b").trajectory.id == ids[2]
    assert labelling.next_item(store, user_id=cal.id) is None
    # Tab A's own two are on its screen (excluded), the third is tab B's: nothing for A.
    assert labelling.next_item(store, user_id=cal.id, session="tab-a", exclude=ids[:2]) is None


def test_concurrent_sessions_never_get_the_same_item(store: Store, make_trajectory: Any) -> None:
    _pool(store, make_trajectory, 24)
    cal, _ = store.users.create("cal", "calibrator")

    def fetch(i: int) -> int:
        return _next(store, cal.id, session=f"tab-{i}").trajectory.id

    with ThreadPoolExecutor(max_workers=6) as pool:
        got = list(pool.map(fetch, range(12)))
    assert len(set(got)) == 12


def test_a_second_grade_is_stored_only_for_a_probe(store: Store, make_trajectory: Any) -> None:
    _pool(store, make_trajectory, labelling.PROBE_EVERY + 3)
    cal, _ = store.users.create("cal", "calibrator")

    def grade(tid: int, key: str) -> bool:
        return store.labels.add(user_id=cal.id, trajectory_id=tid, grade=6.0, client_key=key)[1]

    graded = []
    for i in range(labelling.PROBE_EVERY):
        item = _next(store, cal.id)
        assert not item.probe
        assert grade(item.trajectory.id, f"k{i}")
        graded.append(item.trajectory.id)
    with pytest.raises(ConflictError, match="graded by you already"):
        grade(graded[3], "again")  # not handed back: a second grade is refused
    assert grade(graded[3], "k3") is False  # a retry of the stored key is still answered
    probe = _next(store, cal.id)
    assert probe.probe and probe.trajectory.id == graded[0]
    assert grade(graded[0], "probe")  # the repeated probe: a second grade, once
    with pytest.raises(ConflictError):
        grade(graded[0], "third")
    assert len(store.labels.list(user_id=cal.id, trajectory_id=graded[0])) == 2
    # An undone probe grade can be given again (undo then re-grade), still only once.
    [repeat] = [x for x in store.labels.list(user_id=cal.id) if x.client_key == "probe"]
    store.labels.delete(repeat.id, user_id=cal.id)
    assert grade(graded[0], "probe-regraded")
    with pytest.raises(ConflictError):
        grade(graded[0], "fourth")
    # Re-grade of a first grade: undo, then the grade slot is free again.
    [first] = store.labels.list(user_id=cal.id, trajectory_id=graded[5])
    store.labels.delete(first.id, user_id=cal.id)
    assert grade(graded[5], "regraded")
    assert store.trajectories.get(graded[5]).n_labels == 1


def test_migration_keeps_duplicate_grades_stored_before_it(store_url: str) -> None:
    engine = create_store_engine(store_url)
    migrate(engine, "base", downgrade=True)
    migrate(engine, "0005")
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO users (id, name, role, token_hash, created_at, disabled) "
                          "VALUES (1, 'cal', 'calibrator', 'h', :now, false)"),
                     {"now": datetime.now(UTC)})  # fmt: skip
        conn.execute(text(
            "INSERT INTO trajectories (id, region, region_seq, source, n_samples, t, y_norm, "
            "y_phys, reference, y0, feature_set, feature_version, features, n_labels, "
            "created_at) VALUES (1, 0, 0, 'synthetic', 1, :b, :b, :b, :b, :b, 'x', 1, :b, 3, "
            ":now)"), {"b": b"", "now": datetime.now(UTC)})  # fmt: skip
        for i in range(3):
            conn.execute(text(
                "INSERT INTO labels (trajectory_id, user_id, grade, kind, client_key, "
                "created_at) VALUES (1, 1, 5.0, 'human', :k, :now)"),
                {"k": f"k{i}", "now": datetime.now(UTC)})  # fmt: skip
    migrate(engine, "head")
    with engine.connect() as conn:
        flags = conn.execute(text("SELECT probe FROM labels ORDER BY id")).scalars().all()
    engine.dispose()
    assert [bool(f) for f in flags] == [False, True, True]  # no grade lost, one first grade
    reopened = open_store(store_url)
    try:
        assert reopened.labels.count() == 3
    finally:
        reopened.close()
