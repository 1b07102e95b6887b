"""Objectives over a plant set: aggregation, chattering never wins, misconfiguration raises."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from mpctune.errors import InvalidInputError
from mpctune.expert import CALIBRATORS
from mpctune.mpc import OffsetFree, Weights
from mpctune.plant import default_regions
from mpctune.plant.plantset import NAMED_PLANTS, PlantSet, plant_set
from mpctune.tuning import FeatureCost, LearnedCost
from mpctune.tuning.objectives import WORST_BADNESS

CAL = CALIBRATORS["balanced"]
PAIR = PlantSet((NAMED_PLANTS["airpath4"], NAMED_PLANTS["wahlstrom"]), name="pair")
CALM = Weights(np.eye(4), np.eye(4), 3.0 * np.eye(3))
NERVOUS = Weights(np.eye(4), 10.0 * np.eye(4), 0.01 * np.eye(3))


@pytest.fixture(scope="module")
def region() -> Any:
    return default_regions().regions[6]


@pytest.mark.parametrize("aggregate", ["mean", "worst", "quantile"])
def test_costs_combine_per_plant_costs_by_the_sets_rule(region: Any, aggregate: str) -> None:
    plants = PlantSet(PAIR.plants, aggregate=aggregate, quantile=0.25)  # type: ignore[arg-type]
    robust = FeatureCost(cost=CAL.true_badness, plants=plants)
    weights = [Weights.default(), CALM]
    per_plant = np.vstack([robust.costs_on(p, region, weights) for p in plants.plants])
    single = [FeatureCost(plant=p, cost=CAL.true_badness)(region, weights) for p in plants.plants]
    np.testing.assert_array_equal(per_plant, np.vstack(single))
    expected = {
        "mean": per_plant.mean(axis=0),
        "worst": per_plant.max(axis=0),
        "quantile": np.quantile(per_plant, 0.25, axis=0),
    }[aggregate]
    np.testing.assert_allclose(robust(region, weights), expected, rtol=1e-12)


def test_a_candidate_that_chatters_on_the_engine_never_wins(region: Any) -> None:
    # Near-floor R is fine on the design model but chatters on the higher-fidelity plant:
    # on the pair it scores at least the failure cost there, so it cannot win.
    design = FeatureCost(cost=CAL.true_badness)
    robust = FeatureCost(cost=CAL.true_badness, plants=plant_set({"plants": ["airpath4",
                         "wahlstrom"], "aggregate": "worst"}))  # fmt: skip
    hifi = FeatureCost(plant="wahlstrom", cost=CAL.true_badness)
    features = hifi.features(region, [NERVOUS])[0]
    assert features is not None and features.failure is not None
    assert features.failure.unacceptable
    costs = robust(region, [NERVOUS, CALM])
    assert costs[0] >= WORST_BADNESS > costs[1]
    assert design(region, [NERVOUS])[0] < WORST_BADNESS  # the design model alone is fooled


def test_under_the_mean_a_failure_on_one_plant_still_scores_the_failure_cost(region: Any) -> None:
    # The mean of (design-model cost, failure cost) would be about half the failure cost:
    # a chattering candidate would then beat every calm one whose mean is above that.
    robust = FeatureCost(cost=CAL.true_badness, plants=PAIR)  # aggregate "mean"
    per_plant = np.vstack([robust.costs_on(p, region, [NERVOUS, CALM]) for p in PAIR.plants])
    assert per_plant[:, 0].mean() < WORST_BADNESS  # what the plain mean would give
    costs = robust(region, [NERVOUS, CALM])
    assert costs[0] >= WORST_BADNESS > costs[1]
    np.testing.assert_allclose(costs[1], per_plant[:, 1].mean(), rtol=1e-12)


def test_offset_free_objective_simulates_the_offset_free_controller(region: Any) -> None:
    plain = FeatureCost(plant="airpath4-lag-slow", cost=CAL.true_badness)
    free = FeatureCost(plant="airpath4-lag-slow", cost=CAL.true_badness, offset_free=OffsetFree())
    a, b = plain.features(region, [CALM])[0], free.features(region, [CALM])[0]
    assert a is not None and b is not None
    names = list(a.feature_set.names)
    sse = [names.index("y1_steady_state_error"), names.index("y2_steady_state_error")]
    assert np.max(b.values[sse]) < np.max(a.values[sse])
    assert free.provenance.offset_free == OffsetFree().to_dict()


def test_provenance_names_the_plant_set() -> None:
    p = FeatureCost(cost=CAL.true_badness, plants=plant_set("robust")).provenance
    assert p.plant == "robust"
    assert p.plant_set is not None
    assert [q["name"] for q in p.plant_set["plants"]] == list(plant_set("robust").names)


def test_feature_cost_given_positionally_raises_at_construction() -> None:
    with pytest.raises(InvalidInputError, match="unknown plant"):
        FeatureCost(CAL.true_badness)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="callable"):
        FeatureCost(plant="airpath4")


def test_misspelt_plant_raises_at_construction() -> None:
    with pytest.raises(InvalidInputError, match="unknown plant 'wahlstroem'"):
        FeatureCost(plant="wahlstroem", cost=CAL.true_badness)
    with pytest.raises(InvalidInputError, match="unknown plant set"):
        plant_set("robus")


def test_learned_cost_without_a_model_raises() -> None:
    with pytest.raises(InvalidInputError, match="cost model"):
        LearnedCost()


def test_guarded_set_adds_each_plants_excess_over_the_baseline() -> None:
    guarded = PlantSet(PAIR.plants, name="pair", guard=True)
    costs = np.array([[1.0, 4.0, 2.0], [5.0, 1.0, 3.0]])  # (plants, candidates)
    baseline = np.array([2.0, 2.0])
    np.testing.assert_allclose(
        guarded.combine(costs, baseline), costs.mean(axis=0) + np.array([3.0, 2.0, 1.0])
    )
    with pytest.raises(InvalidInputError, match="baseline"):
        guarded.combine(costs)
    assert PlantSet.from_dict(guarded.to_dict()) == guarded
    assert plant_set("robust").guard and not plant_set({"plants": ["airpath4"]}).guard
    with pytest.raises(InvalidInputError, match="guard"):
        plant_set({"plants": ["airpath4"], "guard": "yes"})


def test_under_the_guard_a_loss_on_one_plant_is_not_bought_by_gains_elsewhere(
    region: Any,
) -> None:
    """The guard's baseline is the default weights on each plant: a candidate worse than
    them on one plant pays that excess in full, not 1/n of it."""
    guarded = PlantSet(PAIR.plants, name="pair", guard=True)
    objective = FeatureCost(cost=CAL.true_badness, plants=guarded)
    plain = FeatureCost(cost=CAL.true_badness, plants=PAIR)
    baseline = objective.baseline_costs(region)
    np.testing.assert_allclose(
        baseline, [plain.costs_on(p, region, [Weights.default()])[0] for p in PAIR.plants]
    )
    weights = [Weights.default(), CALM]
    per_plant = np.vstack([plain.costs_on(p, region, weights) for p in PAIR.plants])
    excess = np.maximum(per_plant - baseline[:, None], 0.0).sum(axis=0)
    np.testing.assert_allclose(objective(region, weights), plain(region, weights) + excess)
    assert excess[0] == 0.0  # the baseline itself pays nothing
