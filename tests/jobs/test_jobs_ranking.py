"""The active-learning ranking is precomputed by the worker after a train or generate task,
so the first ``/labelling/next`` after one does not compute it on the request path."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from sqlalchemy import func, select

from mpctune import labelling
from mpctune.jobs import tasks
from mpctune.labelling import ranking
from mpctune.store import Store, TrajectoryIn
from mpctune.store.models import QueryRanking


def _rankings(store: Store) -> int:
    with store.session() as s:
        return int(s.scalar(select(func.count(QueryRanking.id))) or 0)


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_train_and_generate_tasks_leave_the_ranking_ready(
    store: Store, cost_model_id: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    rng = np.random.default_rng(3)
    t = np.linspace(0.0, 5.0, 51)
    y = np.column_stack([1.0 - np.exp(-t), 1.0 - np.exp(-2 * t)])
    pool = [
        TrajectoryIn(
            region=r % 12, source="synthetic", t=t, y_norm=y, y_phys=y, reference=np.ones(2),
            y0=np.zeros(2), feature_set="extended", feature_version=1,
            features=rng.uniform(0.0, 1.0, 13), key=f"pool:{r}",
        )
        for r in range(30)
    ]  # fmt: skip
    store.trajectories.add_many(pool)
    calls: list[str] = []

    def fake_task(store_: Store, job_id: int, args: dict[str, Any], progress: Any) -> Any:
        calls.append("ran")
        return {"trajectories": 0}

    monkeypatch.setattr(tasks, "resolve", lambda task: fake_task)
    job = store.jobs.create("generate", {}, None)
    assert _rankings(store) == 0
    tasks.run(store, job.id, "generate", {}, progress=None)  # type: ignore[arg-type]
    assert calls == ["ran"] and _rankings(store) == 1  # computed in the worker
    computed: list[int] = []
    monkeypatch.setattr(ranking, "_rank_pool", lambda *a: computed.append(1))
    user, _ = store.users.create("cal", "calibrator")
    found = labelling.next_item(store, user_id=user.id)
    assert found is not None and computed == [] and _rankings(store) == 1  # not on the request
    tasks.run(store, job.id, "tune_plan", {}, progress=None)  # type: ignore[arg-type]
    assert _rankings(store) == 1  # other tasks leave it alone
