"""Undo of a label: atomic under concurrency, a soft delete with an audit trail, and
models' provenance that keeps naming existing labels (both databases)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import pytest

from mpctune.errors import ConflictError, NotFoundError, PermissionDeniedError
from mpctune.store import Store


def test_concurrent_undo_of_one_label_succeeds_once(store: Store, make_trajectory: Any) -> None:
    user, _ = store.users.create("cal", "calibrator")
    other, _ = store.users.create("cal2", "calibrator")
    [tid] = store.trajectories.add_many([make_trajectory()])
    kept, _ = store.labels.add(user_id=other.id, trajectory_id=tid, grade=4.0, client_key="a")
    label, _ = store.labels.add(user_id=user.id, trajectory_id=tid, grade=6.0, client_key="b")
    assert store.trajectories.get(tid).n_labels == 2

    def undo(_: int) -> str:
        try:
            store.labels.delete(label.id, user_id=user.id)
        except NotFoundError:
            return "404"
        return "204"

    with ThreadPoolExecutor(max_workers=8) as pool:
        outcomes = list(pool.map(undo, range(16)))
    assert outcomes.count("204") == 1 and outcomes.count("404") == 15
    assert store.trajectories.get(tid).n_labels == 1  # decremented exactly once
    assert [x.id for x in store.labels.list()] == [kept.id]
    assert len(store.audit.list(object_kind="label", object_id=label.id)) == 1


def test_undo_is_soft_audited_and_keeps_provenance_true(store: Store, make_trajectory: Any) -> None:
    cal, _ = store.users.create("cal", "calibrator")
    other, _ = store.users.create("cal2", "calibrator")
    [tid] = store.trajectories.add_many([make_trajectory()])
    label, _ = store.labels.add(user_id=cal.id, trajectory_id=tid, grade=7.5, client_key="k")
    with pytest.raises(PermissionDeniedError):
        store.labels.delete(label.id, user_id=other.id)
    model = store.cost_models.add(
        "m", b"x", metrics={}, feature_set="extended",
        provenance={"label_ids": [label.id]}, n_labels=1,
    )  # fmt: skip
    undone = store.labels.delete(label.id, user_id=cal.id)
    assert undone.deleted_by == cal.id and undone.deleted_at is not None
    # Every read but an explicit one ignores it ...
    assert store.labels.list() == [] and store.labels.count() == 0
    assert len(store.labels.training_set().grades) == 0
    with pytest.raises(NotFoundError):
        store.labels.get(label.id)
    # ... and the model's provenance still names a stored label, with its grade.
    for label_id in store.cost_models.get(model.id).provenance["label_ids"]:
        kept = store.labels.get(label_id, include_deleted=True)
        assert kept.grade == 7.5 and kept.deleted_at is not None
    (event,) = store.audit.list(object_kind="label", object_id=label.id)
    assert (event.action, event.actor_id) == ("undo", cal.id)
    assert event.detail["grade"] == 7.5 and event.detail["trajectory_id"] == tid
    # A late retry of the original grade does not bring it back.
    with pytest.raises(ConflictError, match="was undone"):
        store.labels.add(user_id=cal.id, trajectory_id=tid, grade=7.5, client_key="k")
    again, created = store.labels.add(user_id=cal.id, trajectory_id=tid, grade=8.0, client_key="k2")
    assert created and store.trajectories.get(tid).n_labels == 1
    assert [x.id for x in store.labels.list()] == [again.id]
