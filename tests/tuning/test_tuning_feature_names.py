"""Feature costs written by feature name (``FeatureCost.from_weights``)."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.features import EXTENDED, PAPER_8
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.tuning import FeatureCost
from mpctune.tuning.objectives import LinearFeatureScore


def test_named_weights_score_the_named_columns() -> None:
    cost = FeatureCost.from_weights({"y1_overshoot": 2.0, "y2_settling_time": 0.5})
    F = np.arange(2 * EXTENDED.size, dtype=np.float64).reshape(2, EXTENDED.size)
    i, j = EXTENDED.index("y1_overshoot"), EXTENDED.index("y2_settling_time")
    assert_allclose(cost.score(F), 2.0 * F[:, i] + 0.5 * F[:, j], rtol=1e-15)
    assert cost.provenance.kind == "given"
    assert cost.provenance.name == "y1_overshoot*2 + y2_settling_time*0.5"


def test_named_cost_of_a_simulated_response_matches_its_features() -> None:
    region = default_regions()[5]
    cost = FeatureCost.from_weights({"y1_settling_time": 1.0, "u_vgt_effort": 0.1})
    got = cost(region, [Weights.default()])[0]
    (features,) = cost.features(region, [Weights.default()])
    assert features is not None
    want = features["y1_settling_time"] + 0.1 * features["u_vgt_effort"]
    assert got == pytest.approx(want, rel=1e-12)


def test_misspelt_name_raises_and_lists_the_valid_names() -> None:
    with pytest.raises(InvalidInputError) as info:
        FeatureCost.from_weights({"y1_overshot": 1.0})
    message = str(info.value)
    assert "y1_overshot" in message
    assert all(name in message for name in EXTENDED.names)


def test_names_are_checked_against_the_chosen_feature_set() -> None:
    with pytest.raises(InvalidInputError, match="u_thr_effort"):
        FeatureCost.from_weights({"u_thr_effort": 1.0}, feature_set=PAPER_8)
    cost = FeatureCost.from_weights({"y1_undershoot": 1.0}, feature_set=PAPER_8)
    assert cost.feature_set is PAPER_8
    score = LinearFeatureScore.from_mapping({"y1_undershoot": 1.0}, EXTENDED)
    with pytest.raises(InvalidInputError, match="another feature set"):
        FeatureCost(cost=score, feature_set=PAPER_8)


@pytest.mark.parametrize(
    "weights", [{}, {"y1_overshoot": float("nan")}, {"y1_overshoot": 0.0}, [("y1_overshoot", 1)]]
)
def test_bad_weights_raise(weights: object) -> None:
    with pytest.raises(InvalidInputError):
        FeatureCost.from_weights(weights)  # type: ignore[arg-type]


def test_other_options_pass_through_and_the_cost_pickles() -> None:
    cost = FeatureCost.from_weights({"y2_iae": 1.0}, plant="airpath4-lag", failure_cost=50.0)
    assert cost.provenance.plant == "airpath4-lag"
    assert cost.failure_cost == 50.0
    with pytest.raises(InvalidInputError):
        FeatureCost.from_weights({"y2_iae": 1.0}, plant="airpath5")
    again = pickle.loads(pickle.dumps(cost))
    F = np.ones((1, EXTENDED.size))
    assert_allclose(again.score(F), cost.score(F))
