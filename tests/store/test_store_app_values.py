"""app_values (named JSON values) and per-output comparison verdicts, on every backend."""

from __future__ import annotations

from typing import Any

import pytest

from mpctune.errors import InvalidInputError
from mpctune.store import Store


def test_put_get_and_replace(store: Store) -> None:
    user, _ = store.users.create("admin-kv", "admin")
    assert store.app_values.get("rubric") is None
    first = store.app_values.put("rubric", {"boost": {"0": "bad"}}, user_id=user.id)
    assert first.value == {"boost": {"0": "bad"}} and first.updated_by == user.id
    second = store.app_values.put("rubric", {"boost": {"0": "worse"}}, user_id=None)
    got = store.app_values.get("rubric")
    assert got is not None and got.value == {"boost": {"0": "worse"}} and got.updated_by is None
    assert second.updated_at >= first.updated_at
    with pytest.raises(InvalidInputError):
        store.app_values.put("bad key!", {}, user_id=None)
    with pytest.raises(InvalidInputError):
        store.app_values.put("rubric", [1, 2], user_id=None)  # type: ignore[arg-type]


def test_comparison_verdicts_round_trip(store: Store, make_trajectory: Any) -> None:
    user, _ = store.users.create("cal-kv", "calibrator")
    a, b = store.trajectories.add_many([make_trajectory(1), make_trajectory(1)])
    record, created = store.comparisons.add(
        user_id=user.id, a_id=a, b_id=b, outcome="tie", client_key="k", verdicts={"egr": "b"}
    )
    assert created and record.verdicts == {"egr": "b"}
    assert store.comparisons.list(user_id=user.id)[0].verdicts == {"egr": "b"}
    with pytest.raises(InvalidInputError):
        store.comparisons.add(
            user_id=user.id, a_id=a, b_id=b, outcome="a", client_key="k2", verdicts={"x": "a"}
        )


def test_worker_is_warming_up_until_marked_ready(store: Store) -> None:
    store.workers.beat("h-w0", hostname="h", pid=10)
    [w] = store.workers.list()
    assert w.ready_at is None
    store.workers.mark_ready("h-w0", hostname="h", pid=10)
    store.workers.beat("h-w0", hostname="h", pid=10)  # later beats keep it ready
    [w] = store.workers.list()
    assert w.ready_at is not None
    store.workers.beat("h-w0", hostname="h", pid=11)  # restarted: warms up again
    assert store.workers.list()[0].ready_at is None
    store.workers.mark_ready("h-w1", hostname="h", pid=12)  # no row yet: one is made
    assert {x.executor_id: x.ready_at is not None for x in store.workers.list()}["h-w1"]
