"""Objectives: learned cost with uncertainty penalty, given feature cost, failure scoring."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from mpctune.costmodel import LabelSet, TrainConfig, train_cost_model
from mpctune.expert import CALIBRATORS
from mpctune.features import EXTENDED, Failure, Features
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.tuning import DEFAULT, FeatureCost, LearnedCost, RegionObjective, tune_region

CAL = CALIBRATORS["balanced"]


@pytest.fixture(scope="module")
def model():  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(0)
    F = np.abs(rng.normal(size=(120, EXTENDED.size))) * np.array(
        [10, 5, 1.5, 2, 30, 5, 1.5, 2, 2, 2, 2, 0.5, 0.5]
    )
    labels = LabelSet(F, CAL.true_grade(F), feature_set=EXTENDED)
    config = TrainConfig(ensemble=3, max_epochs=300, patience=50)
    return train_cost_model(labels, config=config, seed=0)


@pytest.fixture(scope="module")
def region() -> Any:
    return default_regions().regions[3]


def test_learned_cost_is_the_model_badness_of_the_response(model, region) -> None:  # type: ignore[no-untyped-def]
    objective = LearnedCost(model=model)
    assert isinstance(objective, RegionObjective)
    weights = [Weights.default(), Weights(np.eye(4), 5 * np.eye(4), 0.1 * np.eye(3))]
    features = objective.features(region, weights)
    F = np.vstack([f.values for f in features if f is not None])
    np.testing.assert_allclose(objective(region, weights), model.badness(F), rtol=1e-12)


def test_uncertainty_penalty_adds_the_ensemble_spread(model, region) -> None:  # type: ignore[no-untyped-def]
    weights = [Weights.default(), Weights(0.2 * np.eye(4), np.eye(4), 2 * np.eye(3))]
    plain = LearnedCost(model=model)(region, weights)
    penalised = LearnedCost(model=model, uncertainty_penalty=2.0)(region, weights)
    F = np.vstack([f.values for f in LearnedCost(model=model).features(region, weights) if f])
    std = model.predict_with_uncertainty(F).std
    np.testing.assert_allclose(penalised - plain, 2.0 * std, rtol=1e-9, atol=1e-12)
    assert np.all(std > 0.0)


def test_learned_cost_provenance_identifies_the_model(model) -> None:  # type: ignore[no-untyped-def]
    a = LearnedCost(model=model, uncertainty_penalty=0.5).provenance
    assert a.kind == "learned" and a.plant == "airpath4" and a.uncertainty_penalty == 0.5
    assert a.cost_model_id is not None and len(a.cost_model_id) == 16
    assert a.feature_set == f"{EXTENDED.name} v{EXTENDED.version}"
    named = LearnedCost(model=model, model_id="7", model_version="3").provenance
    assert (named.cost_model_id, named.cost_model_version) == ("7", "3")


def test_tuning_on_the_learned_cost_lowers_it(model, region) -> None:  # type: ignore[no-untyped-def]
    small = DEFAULT.with_overrides(n_initial=6, n_restarts=1, iterations=4, directions=2)
    result = tune_region(region, LearnedCost(model=model), preset=small, seed=3)
    assert result.cost <= min(result.default_cost, result.initial_best_cost)
    assert result.provenance.cost_model_id == LearnedCost(model=model).provenance.cost_model_id


@dataclass(frozen=True)
class _CannedFeatures(FeatureCost):
    """A FeatureCost whose 'simulation' returns prepared features (failure scoring test)."""

    canned: tuple[Features | None, ...] = ()

    def features(
        self, region: Any, weights: Sequence[Weights], *, plant: Any = None
    ) -> list[Features | None]:
        return list(self.canned)


def test_failed_responses_score_at_least_the_failure_cost() -> None:
    ok = Failure((False, False), (False, False), (False, False))
    oscillating = Failure((False, False), (True, False), (False, False))
    stalled = Failure((False, False), (False, False), (False, True), ("u_egr",))
    chattering = Failure((False,) * 2, (False,) * 2, (False,) * 2, (), (False, True))
    values = np.zeros(EXTENDED.size)
    failures = (ok, oscillating, stalled, chattering)
    canned = (*(Features(values, EXTENDED, f) for f in failures), None)
    objective = _CannedFeatures(cost=lambda F: np.full(len(F), 2.0), canned=canned)
    costs = objective(None, [Weights.default()] * 5)
    np.testing.assert_allclose(costs, [2.0, 10.0, 10.0, 10.0, 11.0])


def test_feature_cost_records_a_given_objective() -> None:
    p = FeatureCost(cost=CAL.true_badness, name=CAL.name, plant="wahlstrom").provenance
    assert (p.kind, p.name, p.plant, p.cost_model_id) == ("given", CAL.name, "wahlstrom", None)
