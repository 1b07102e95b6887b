"""Admission at submit: ids in range, referenced objects exist, preconditions, quotas."""

from __future__ import annotations

from typing import Any

import pytest

from mpctune.errors import ConflictError, InvalidInputError
from mpctune.jobs.admission import QuotaExceededError, Quotas, tune_evaluations
from mpctune.jobs.params import TuneParams
from mpctune.jobs.service import cancel_job, submit_job
from mpctune.store import Store


@pytest.mark.parametrize("bad", [2**31, 10**30, 0])
def test_ids_out_of_range_are_refused(store: Store, bad: int) -> None:
    with pytest.raises(InvalidInputError, match="cost_model_id"):
        submit_job(store, kind="tune", params={"cost_model_id": bad}, submitted_by=None)
    with pytest.raises(InvalidInputError, match="controller_set_id"):
        submit_job(store, kind="validate", params={"controller_set_id": bad}, submitted_by=None)
    assert store.jobs.list() == []


def test_references_and_preconditions_are_checked(store: Store, make_trajectory: Any) -> None:
    with pytest.raises(ConflictError, match="tune needs a cost model"):
        submit_job(store, kind="tune", params={}, submitted_by=None)
    with pytest.raises(InvalidInputError, match=r"params\.cost_model_id: cost model 7 not found"):
        submit_job(store, kind="tune", params={"cost_model_id": 7}, submitted_by=None)
    with pytest.raises(InvalidInputError, match=r"params\.controller_set_id: .*5 not found"):
        submit_job(store, kind="validate", params={"controller_set_id": 5}, submitted_by=None)
    user, _ = store.users.create("cal", "calibrator")
    ids = store.trajectories.add_many([make_trajectory(r % 12) for r in range(10)])
    for i, tid in enumerate(ids[:9]):
        store.labels.add(user_id=user.id, trajectory_id=tid, grade=5.0, client_key=f"k{i}")
    with pytest.raises(ConflictError, match=r"at least 10 labels.*there are 9"):
        submit_job(store, kind="train", params={}, submitted_by=None)
    store.labels.add(user_id=user.id, trajectory_id=ids[9], grade=5.0, client_key="k9")
    assert submit_job(store, kind="train", params={}, submitted_by=None).kind == "train"


def test_job_size_is_counted_and_limited(store: Store, cost_model_id: int) -> None:
    small = TuneParams(cost_model_id=cost_model_id, n_initial=3, iterations=4, n_restarts=2)
    # The default preset probes 4 directions by central differences, plus the centre: 9
    # evaluations an iteration; 12 regions x (1 default + 3 initial + 2 restarts x 4 x 9).
    assert tune_evaluations(small) == 12 * (1 + 3 + 2 * 4 * 9)
    largest = {"cost_model_id": cost_model_id, "n_initial": 500, "iterations": 2000,
               "n_restarts": 16}  # fmt: skip
    with pytest.raises(InvalidInputError, match=r"evaluations, over the limit of 120000"):
        submit_job(store, kind="tune", params=largest, submitted_by=None)
    assert store.jobs.list() == []


def test_open_jobs_are_limited_per_user_and_overall(store: Store, system_url: str) -> None:
    eve, _ = store.users.create("eve", "engineer")
    bob, _ = store.users.create("bob", "engineer")
    quotas = Quotas(open_per_user=2, open_total=3)
    params = {"n_closed_loop": 2}

    def submit(user_id: int, key: str | None = None) -> Any:
        return submit_job(store, kind="generate", params=params, submitted_by=user_id,
                          client_key=key, quotas=quotas)  # fmt: skip

    first = submit(eve.id, "a")
    submit(eve.id)
    with pytest.raises(QuotaExceededError, match="limit per user is 2"):
        submit(eve.id)
    assert submit(eve.id, "a").id == first.id  # a retry of a queued job is not refused
    submit(bob.id)
    with pytest.raises(QuotaExceededError, match="limit for everyone is 3"):
        submit(bob.id)
    cancel_job(store, job_id=first.id)  # a finished job frees its slot
    assert submit(bob.id).submitted_by == bob.id
