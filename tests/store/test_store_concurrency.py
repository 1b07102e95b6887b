"""Concurrent writers: the same client key from many threads stores one label."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

from mpctune.store import Store


def test_concurrent_same_key_stores_one_label(store: Store, make_trajectory: Any) -> None:
    user, _ = store.users.create("cal", "calibrator")
    [tid] = store.trajectories.add_many([make_trajectory()])

    def submit(_: int) -> bool:
        _, created = store.labels.add(
            user_id=user.id, trajectory_id=tid, grade=6.0, client_key="same"
        )
        return created

    with ThreadPoolExecutor(max_workers=8) as pool:
        created = list(pool.map(submit, range(16)))
    assert sum(created) == 1
    assert store.labels.count() == 1
    assert store.trajectories.get(tid).n_labels == 1


def test_concurrent_distinct_keys_all_stored(store: Store, make_trajectory: Any) -> None:
    user, _ = store.users.create("cal", "calibrator")
    ids = store.trajectories.add_many([make_trajectory(r % 12) for r in range(8)])

    def submit(i: int) -> None:
        store.labels.add(user_id=user.id, trajectory_id=ids[i % 8], grade=5.0, client_key=f"k{i}")

    with ThreadPoolExecutor(max_workers=8) as pool:
        list(pool.map(submit, range(40)))
    assert store.labels.count(user_id=user.id) == 40
    assert sum(store.trajectories.get(t).n_labels for t in ids) == 40
