"""The storage contract, run over SQLite and PostgreSQL."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import ConflictError, InvalidInputError, NotFoundError, PermissionDeniedError
from mpctune.store import JobStatus, LabelKind, Role, Store


def test_users_tokens_are_hashed_and_looked_up(store: Store) -> None:
    user, token = store.users.create("ada", "engineer")
    assert user.role is Role.ENGINEER
    assert len(token) >= 40
    assert store.users.by_token(token) == user
    assert store.users.by_token(token + "x") is None
    assert store.users.list() == [user]
    with pytest.raises(ConflictError):
        store.users.create("ada", "admin")
    with pytest.raises(InvalidInputError, match="role"):
        store.users.create("bob", "boss")


def test_roles_are_ordered() -> None:
    assert Role.ADMIN.allows(Role.ENGINEER)
    assert Role.ENGINEER.allows(Role.CALIBRATOR)
    assert not Role.CALIBRATOR.allows(Role.ENGINEER)


def test_trajectory_arrays_round_trip_exactly(store: Store, make_trajectory: Any) -> None:
    item = make_trajectory(3, u=np.full((51, 3), 42.5), weights={"P": [[1.0]]})
    [tid] = store.trajectories.add_many([item])
    got = store.trajectories.get(tid)
    assert_allclose(got.t, item.t, rtol=0, atol=0)
    assert_allclose(got.y_norm, item.y_norm, rtol=0, atol=0)
    assert_allclose(got.y_phys, item.y_phys, rtol=0, atol=0)
    assert got.u is not None
    assert_allclose(got.u, item.u, rtol=0, atol=0)
    assert_allclose(got.features, item.features, rtol=0, atol=0)
    assert got.region == 3 and got.weights == {"P": [[1.0]]} and got.n_labels == 0
    assert not got.t.flags.writeable


def test_trajectory_validation_names_the_field(store: Store, make_trajectory: Any) -> None:
    with pytest.raises(InvalidInputError, match="y_norm"):
        store.trajectories.add_many([make_trajectory(0, y_norm=np.zeros((51, 3)))])
    with pytest.raises(InvalidInputError, match="region"):
        store.trajectories.add_many([make_trajectory(12)])
    with pytest.raises(InvalidInputError, match="features"):
        store.trajectories.add_many([make_trajectory(0, features=np.array([np.nan]))])
    assert store.trajectories.count() == 0


def test_trajectory_keys_make_add_many_idempotent(store: Store, make_trajectory: Any) -> None:
    first = store.trajectories.add_many([make_trajectory(r, key=f"j1:{r}") for r in range(3)])
    again = store.trajectories.add_many([make_trajectory(r, key=f"j1:{r}") for r in range(4)])
    assert again[:3] == first
    assert store.trajectories.count() == 4
    assert [t.region for t in store.trajectories.list(region=2)] == [2]


def test_labels_are_idempotent_by_user_and_key(store: Store, make_trajectory: Any) -> None:
    user, _ = store.users.create("cal", "calibrator")
    [tid] = store.trajectories.add_many([make_trajectory()])
    first, created = store.labels.add(
        user_id=user.id, trajectory_id=tid, grade=7.5, client_key="k1", time_taken_ms=1800
    )
    again, created_again = store.labels.add(
        user_id=user.id, trajectory_id=tid, grade=7.5, client_key="k1", time_taken_ms=1800
    )
    assert created and not created_again and again == first
    assert first.time_taken_ms == 1800 and first.kind is LabelKind.HUMAN
    with pytest.raises(ConflictError):
        store.labels.add(user_id=user.id, trajectory_id=tid, grade=3.0, client_key="k1")
    assert store.trajectories.get(tid).n_labels == 1
    assert store.labels.count() == 1


def test_label_validation_and_missing_trajectory(store: Store) -> None:
    user, _ = store.users.create("cal", "calibrator")
    with pytest.raises(InvalidInputError, match="grade"):
        store.labels.add(user_id=user.id, trajectory_id=1, grade=11.0, client_key="k")
    with pytest.raises(NotFoundError, match="trajectory"):
        store.labels.add(user_id=user.id, trajectory_id=999, grade=5.0, client_key="k")


def test_undo_only_own_label(store: Store, make_trajectory: Any) -> None:
    a, _ = store.users.create("a", "calibrator")
    b, _ = store.users.create("b", "calibrator")
    [tid] = store.trajectories.add_many([make_trajectory()])
    label, _ = store.labels.add(user_id=a.id, trajectory_id=tid, grade=5.0, client_key="x")
    with pytest.raises(PermissionDeniedError):
        store.labels.delete(label.id, user_id=b.id)
    store.labels.delete(label.id, user_id=a.id)
    assert store.labels.list() == []
    assert store.trajectories.get(tid).n_labels == 0


def test_synthetic_labels_without_user_are_idempotent(store: Store, make_trajectory: Any) -> None:
    [tid] = store.trajectories.add_many([make_trajectory()])
    one, c1 = store.labels.add(
        user_id=None, trajectory_id=tid, grade=1.0, client_key="s1", kind="synthetic"
    )
    two, c2 = store.labels.add(
        user_id=None, trajectory_id=tid, grade=1.0, client_key="s1", kind="synthetic"
    )
    assert c1 and not c2 and one == two
    assert store.labels.list(kind="synthetic") == [one]


def test_training_set_joins_features(store: Store, make_trajectory: Any) -> None:
    user, _ = store.users.create("cal", "calibrator")
    ids = store.trajectories.add_many([make_trajectory(r) for r in (0, 5)])
    store.labels.add(user_id=user.id, trajectory_id=ids[1], grade=2.0, client_key="a")
    store.labels.add(
        user_id=None, trajectory_id=ids[0], grade=9.0, client_key="b", kind="synthetic"
    )
    ts = store.labels.training_set()
    assert ts.features.shape == (2, 10)
    assert_allclose(ts.grades, [2.0, 9.0], rtol=0, atol=0)
    assert_allclose(ts.features[0], np.linspace(0.0, 1.0, 10) + 5, rtol=0, atol=0)
    assert list(ts.rater_ids) == [user.id, -1] and ts.kinds == ("human", "synthetic")
    assert store.labels.training_set(include_synthetic=False).grades.shape == (1,)


def test_comparisons_are_idempotent(store: Store, make_trajectory: Any) -> None:
    user, _ = store.users.create("cal", "calibrator")
    a, b = store.trajectories.add_many([make_trajectory(0), make_trajectory(0)])
    first, c1 = store.comparisons.add(user_id=user.id, a_id=a, b_id=b, outcome="a", client_key="c")
    again, c2 = store.comparisons.add(user_id=user.id, a_id=a, b_id=b, outcome="a", client_key="c")
    assert c1 and not c2 and first == again
    with pytest.raises(ConflictError):
        store.comparisons.add(user_id=user.id, a_id=a, b_id=b, outcome="tie", client_key="c")
    with pytest.raises(InvalidInputError, match="b_id"):
        store.comparisons.add(user_id=user.id, a_id=a, b_id=a, outcome="a", client_key="d")


def test_job_state_machine(store: Store) -> None:
    user, _ = store.users.create("eng", "engineer")
    job = store.jobs.create("tune", {"seed": 1}, user.id)
    assert job.status is JobStatus.QUEUED and job.started_at is None
    running = store.jobs.update(job.id, status="running", progress=0.25, message="region 3")
    assert running.started_at is not None and running.progress == 0.25
    done = store.jobs.update(job.id, status="succeeded", result={"controller_set_id": 7})
    assert done.finished_at is not None and done.progress == 1.0
    assert done.result == {"controller_set_id": 7}
    with pytest.raises(ConflictError):
        store.jobs.update(job.id, status="running")
    with pytest.raises(ConflictError):
        store.jobs.request_cancel(job.id)
    with pytest.raises(InvalidInputError, match="progress"):
        store.jobs.update(job.id, progress=1.5)
    with pytest.raises(InvalidInputError, match="kind"):
        store.jobs.create("bake", {}, user.id)


def test_cancel_request_and_listing(store: Store) -> None:
    a = store.jobs.create("train", {}, None)
    b = store.jobs.create("generate", {}, None)
    flagged = store.jobs.request_cancel(a.id)
    assert flagged.cancel_requested and flagged.status is JobStatus.QUEUED
    store.jobs.update(a.id, status="cancelled")
    assert [j.id for j in store.jobs.list()] == [b.id, a.id]
    assert [j.id for j in store.jobs.list(status="cancelled")] == [a.id]
    assert [j.id for j in store.jobs.list(kind="generate")] == [b.id]
    with pytest.raises(NotFoundError):
        store.jobs.get(999)


def test_region_results_unique_per_key(store: Store) -> None:
    job = store.jobs.create("tune", {}, None)
    first = store.region_results.put(job.id, 4, 0, {"score": 1.0})
    rerun = store.region_results.put(job.id, 4, 0, {"score": 2.0})
    store.region_results.put(job.id, 4, 1, {"score": 3.0})
    assert rerun == first
    assert [(r.region, r.restart) for r in store.region_results.list(job.id)] == [(4, 0), (4, 1)]


def _regions() -> list[dict[str, Any]]:
    eye = np.eye(4).tolist()
    return [
        {"region": r, "theta": [1500.0, 50.0], "P": eye, "Q": eye, "R": np.eye(3).tolist()}
        for r in range(12)
    ]


def test_cost_models_and_controller_sets(store: Store) -> None:
    m1 = store.cost_models.add("default", b"\x00\x01", {"test": {"rmse": 1.0}}, "extended", {}, 10)
    m2 = store.cost_models.add("default", b"\x02", {}, "extended", {"seed": 0}, 12)
    assert (m1.version, m2.version) == (1, 2)
    assert store.cost_models.latest() == m2 and store.cost_models.get(m1.id).artifact == b"\x00\x01"
    job = store.jobs.create("tune", {}, None)
    cs = store.controller_sets.add(
        regions=_regions(), provenance={"cost_model_id": m2.id}, job_id=job.id, cost_model_id=m2.id
    )
    assert store.controller_sets.add(regions=_regions(), provenance={}, job_id=job.id).id == cs.id
    validated = store.controller_sets.set_validation(cs.id, {"tracking": {"boost_rms_kpa": 1.2}})
    assert validated.validation == {"tracking": {"boost_rms_kpa": 1.2}}
    assert [c.id for c in store.controller_sets.list()] == [cs.id]
    with pytest.raises(InvalidInputError, match="regions"):
        store.controller_sets.add(regions=[{"region": 0}], provenance={})


def test_session_groups_calls_atomically(store: Store) -> None:
    with pytest.raises(RuntimeError), store.session():
        store.users.create("ghost", "calibrator")
        raise RuntimeError("abort")
    assert store.users.list() == []
    with store.session():
        store.users.create("one", "calibrator")
        store.users.create("two", "calibrator")
    assert [u.name for u in store.users.list()] == ["one", "two"]
