"""The train task with rater effects: two calibrators on different scales."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.costmodel import CostModel
from mpctune.jobs.params import TrainParams
from mpctune.jobs.train import train_task
from mpctune.store import Store, TrajectoryIn, TrajectorySource


class _Quiet:
    def __call__(self, fraction: float, message: str = "") -> None:
        return None


def _pool(n: int, rng: np.random.Generator) -> list[TrajectoryIn]:
    t = np.linspace(0.0, 5.0, 51)
    y = np.column_stack([1.0 - np.exp(-t), 1.0 - np.exp(-2 * t)])
    return [
        TrajectoryIn(
            region=i % 12, source=TrajectorySource.SYNTHETIC, t=t, y_norm=y, y_phys=y,
            reference=np.ones(2), y0=np.zeros(2), feature_set="extended", feature_version=1,
            features=rng.uniform(0.0, 1.0, 13), key=f"pool:{i}",
        )
        for i in range(n)
    ]  # fmt: skip


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_rater_effects_recover_a_lenient_calibrators_bias(store: Store) -> None:
    rng = np.random.default_rng(4)
    ids = store.trajectories.add_many(_pool(40, rng))
    strict, _ = store.users.create("strict", "calibrator")
    lenient, _ = store.users.create("lenient", "calibrator")
    for tid in ids:
        f = store.trajectories.get(tid).features
        truth = 8.0 - 6.0 * float(f[:4].mean())  # grades 2–8 from the first four features
        for user, bias in ((strict, 0.0), (lenient, 1.5)):
            grade = float(np.clip(truth + bias + rng.normal(0.0, 0.2), 0.0, 10.0))
            store.labels.add(
                user_id=user.id, trajectory_id=tid, grade=grade, client_key=f"{user.id}-{tid}"
            )
    job = store.jobs.create("train", {}, None)
    args = TrainParams(ensemble=2, use_synthetic=False, rater_effects=True).model_dump()
    out = train_task(store, job.id, args, _Quiet())  # type: ignore[arg-type]
    record = store.cost_models.get(int(out["cost_model_id"]))
    raters = record.provenance["rater_effects"]["raters"]
    assert set(raters) == {str(strict.id), str(lenient.id)}
    gap = raters[str(lenient.id)]["bias"] - raters[str(strict.id)]["bias"]
    assert gap == pytest.approx(1.5, abs=0.5)  # the lenient one's +1.5 is found, not learned
    model = CostModel.from_bytes(record.artifact)
    assert record.provenance["rater_rounds"] == model.provenance["rater_rounds"] == 2
    assert not TrainParams().rater_effects  # a plain train job pools raw grades


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_a_train_job_without_a_test_split_trains_on_every_label(store: Store) -> None:
    rng = np.random.default_rng(5)
    ids = store.trajectories.add_many(_pool(40, rng))
    user, _ = store.users.create("cal", "calibrator")
    for tid in ids:
        f = store.trajectories.get(tid).features
        grade = float(np.clip(8.0 - 6.0 * float(f[:4].mean()) + rng.normal(0.0, 0.2), 0, 10))
        store.labels.add(user_id=user.id, trajectory_id=tid, grade=grade, client_key=str(tid))
    splits = {}
    for share in (0.15, 0.0):
        job = store.jobs.create("train", {}, None)
        args = TrainParams(ensemble=2, use_synthetic=False, test_fraction=share).model_dump()
        out = train_task(store, job.id, args, _Quiet())  # type: ignore[arg-type]
        record = store.cost_models.get(int(out["cost_model_id"]))
        splits[share] = record.provenance["splits"]
        assert record.provenance["config"]["test_fraction"] == share
    assert splits[0.15].count("test") == 6  # 15 % of 40 responses
    assert "test" not in splits[0.0] and splits[0.0].count("dev") == 6
    # A campaign's rounds spend every answer on training (their check is the next round's).
    from mpctune.jobs.campaign import CampaignParams

    assert CampaignParams().train_params(1, 1).test_fraction == 0.0
