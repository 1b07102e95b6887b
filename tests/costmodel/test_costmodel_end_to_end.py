"""End to end with the simulated calibrators of :mod:`mpctune.expert`.

Closed-loop step responses of random tunings plus synthetic responses are graded by a
simulated calibrator; the network, trained on a few hundred of them plus synthesised labels
for clearly unacceptable features, must rank held-out responses like the calibrator.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from mpctune.costmodel import LabelSet, TrainConfig, train_cost_model
from mpctune.expert import (
    CALIBRATORS,
    closed_loop_candidates,
    synthesize_labels,
    synthetic_candidates,
)
from mpctune.features import EXTENDED, feature_matrix
from mpctune.plant import default_regions


@pytest.fixture(scope="module")
def responses() -> np.ndarray:
    rng = np.random.default_rng(2024)
    closed = feature_matrix(closed_loop_candidates(default_regions().regions, 240, rng))
    synthetic = np.vstack([s.features.values for s in synthetic_candidates(120, rng)])
    F = np.vstack([closed, synthetic])
    return F[rng.permutation(F.shape[0])]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["balanced", "egr_focused", "smoothness_focused"])
def test_few_hundred_graded_responses_rank_like_the_calibrator(
    responses: np.ndarray, name: str
) -> None:
    calibrator = CALIBRATORS[name]
    rng = np.random.default_rng(7)
    graded, held_out = responses[:260], responses[260:]
    grades = calibrator.grade(graded, rng)
    labels = LabelSet(
        graded, grades, raters=name, trajectory_ids=np.arange(260), feature_set=EXTENDED
    )
    synth = synthesize_labels(graded, rng, grades=grades)
    labels = labels.concat(
        LabelSet(
            synth.features,
            synth.grades,
            kinds="synthetic",
            weights=synth.weights,
            feature_set=EXTENDED,
        )
    )
    model = train_cost_model(labels, config=TrainConfig(ensemble=3), seed=0)
    rho = stats.spearmanr(model.predict_grade(held_out), calibrator.true_grade(held_out))[0]
    assert held_out.shape[0] == 100
    assert rho >= 0.85, f"held-out ρ {rho:.3f}"
    # Synthesised labels must not distort the graded range: test-split error stays small.
    assert model.metrics["test"].rmse < 1.5
