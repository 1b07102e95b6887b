"""Concurrent writers: the same client key from many threads stores one label; distinct
keys store one label each, but only one first grade per person and response."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

from mpctune.errors import ConflictError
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
    ids = store.trajectories.add_many([make_trajectory(r % 12) for r in range(40)])

    def submit(i: int) -> None:
        store.labels.add(user_id=user.id, trajectory_id=ids[i], grade=5.0, client_key=f"k{i}")

    with ThreadPoolExecutor(max_workers=8) as pool:
        list(pool.map(submit, range(40)))
    assert store.labels.count(user_id=user.id) == 40
    assert sum(store.trajectories.get(t).n_labels for t in ids) == 40


def test_concurrent_grades_of_one_response_by_one_person_store_one(
    store: Store, make_trajectory: Any
) -> None:
    """Two sessions racing to grade the same response: one grade stored, the rest 409."""
    user, _ = store.users.create("cal", "calibrator")
    [tid] = store.trajectories.add_many([make_trajectory()])

    def submit(i: int) -> str:
        try:
            store.labels.add(user_id=user.id, trajectory_id=tid, grade=5.0, client_key=f"k{i}")
        except ConflictError:
            return "409"
        return "201"

    with ThreadPoolExecutor(max_workers=8) as pool:
        outcomes = list(pool.map(submit, range(16)))
    assert outcomes.count("201") == 1 and outcomes.count("409") == 15
    assert store.labels.count(user_id=user.id) == 1
    assert store.trajectories.get(tid).n_labels == 1
