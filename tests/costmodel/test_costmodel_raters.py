"""Rater effects: a calibrator's bias, scale and noise are recovered, and raters combine."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy import stats

from mpctune.costmodel import LabelSet, TrainConfig, train_cost_model
from mpctune.costmodel.raters import (
    NOMINAL_NOISE,
    RaterEffect,
    RaterEffects,
    fit_rater_effects,
    repeat_noise,
    train_with_rater_effects,
)
from mpctune.errors import InvalidInputError

Sampler = Callable[[np.random.Generator, int], np.ndarray]
FAST = TrainConfig(ensemble=3, max_epochs=1500, patience=150)


def _grades(true: np.ndarray, rng: np.random.Generator, a: float, b: float, s: float) -> np.ndarray:
    return np.clip(a + b * true + s * rng.standard_normal(true.shape), 0.0, 10.0)


def test_repeat_noise_is_the_pooled_within_response_spread() -> None:
    rng = np.random.default_rng(0)
    ids = np.repeat(np.arange(200), 3)
    grades = np.clip(5.0 + rng.normal(0.0, 0.7, ids.size), 0, 10)
    labels = LabelSet(np.zeros((ids.size, 2)), grades, raters="r", trajectory_ids=ids)
    sigma, dof = repeat_noise(labels, "r")
    assert dof == 400
    assert sigma == pytest.approx(0.7, rel=0.08)  # 400 dof: standard error ≈ 3.5 %
    assert np.isnan(repeat_noise(labels, "nobody")[0])


def test_effects_of_a_known_latent_are_recovered_exactly_up_to_noise() -> None:
    rng = np.random.default_rng(1)
    g = rng.uniform(1.0, 9.0, 400)
    y = np.concatenate([_grades(g, rng, 0.0, 1.0, 0.2), _grades(g, rng, 1.5, 0.6, 0.2)])
    labels = LabelSet(np.zeros((800, 1)), y, raters=["ref"] * 400 + ["other"] * 400)
    effects = fit_rater_effects(labels, np.concatenate([g, g]), reference="ref")
    assert effects["ref"].bias == pytest.approx(0.0, abs=1e-12)
    assert effects["ref"].scale == pytest.approx(1.0, abs=1e-12)
    assert effects["other"].bias == pytest.approx(1.5, abs=0.1)
    assert effects["other"].scale == pytest.approx(0.6, abs=0.02)
    assert effects["other"].noise == pytest.approx(0.2, abs=0.03)
    assert effects["other"].noise_source == "residuals"


def test_normalised_effects_average_to_the_identity() -> None:
    rng = np.random.default_rng(2)
    g = rng.uniform(1.0, 9.0, 300)
    y = np.concatenate([_grades(g, rng, 1.0, 0.5, 0.1), _grades(g, rng, -1.0, 2.0, 0.1)])
    labels = LabelSet(np.zeros((600, 1)), y, raters=["a"] * 300 + ["b"] * 300)
    effects = fit_rater_effects(labels, np.concatenate([g, g]))
    scales = [effects[r].scale for r in ("a", "b")]
    assert np.exp(np.mean(np.log(scales))) == pytest.approx(1.0, abs=1e-9)
    # Relative habits survive the normalisation: b's scale is 4× a's.
    assert scales[1] / scales[0] == pytest.approx(4.0, rel=0.05)


def test_noisy_rater_weighs_less_and_correction_maps_to_the_reference() -> None:
    effects = RaterEffects(
        {
            "calm": RaterEffect("calm", 0.0, 1.0, NOMINAL_NOISE, 10, 0, "residuals"),
            "loud": RaterEffect("loud", 2.0, 0.5, 0.8, 10, 0, "residuals"),
        }
    )
    labels = LabelSet(np.zeros((3, 1)), [4.0, 4.0, 10.0], raters=["calm", "loud", "loud"])
    out = effects.correct(labels)
    np.testing.assert_allclose(out.grades, [4.0, 4.0, 10.0])  # (4 − 2)/0.5 = 4; 10 censored
    assert out.weights[0] == pytest.approx(1.0)
    assert out.weights[1] == pytest.approx((NOMINAL_NOISE * 0.5 / 0.8) ** 2)
    assert out.weights[1] < out.weights[0]


def test_bad_reference_is_refused() -> None:
    labels = LabelSet(np.zeros((3, 1)), [1.0, 2.0, 3.0], raters="r")
    with pytest.raises(InvalidInputError, match="reference"):
        fit_rater_effects(labels, np.zeros(3), reference="nobody")
    with pytest.raises(InvalidInputError, match="latent"):
        fit_rater_effects(labels, np.zeros(2))


def test_known_bias_and_scale_of_a_simulated_calibrator_are_recovered(
    calibrator, sample_features: Sampler
) -> None:
    """Two calibrators grade different responses; the second is lenient and compressed
    (a = 1.2, b = 0.7, noise 0.3) against the reference: recovered within ±0.35 grade
    points of bias and ±0.08 of scale, and its noise from 60 repeat probes within ±0.1."""
    rng = np.random.default_rng(3)
    F1, F2 = sample_features(rng, 200), sample_features(rng, 200)
    F2 = np.vstack([F2, F2[:60]])  # 60 repeat probes of the second calibrator
    g1 = _grades(calibrator.true_grade(F1), rng, 0.0, 1.0, 0.3)
    g2 = _grades(calibrator.true_grade(F2), rng, 1.2, 0.7, 0.3)
    labels = LabelSet(
        np.vstack([F1, F2]),
        np.concatenate([g1, g2]),
        raters=["ref"] * 200 + ["lenient"] * 260,
        trajectory_ids=np.concatenate(
            [np.arange(200), 1000 + np.arange(200), 1000 + np.arange(60)]
        ),
    )
    model = train_with_rater_effects(labels, config=FAST, seed=0, reference="ref")
    eff = model.provenance["rater_effects"]["raters"]["lenient"]
    assert eff["bias"] == pytest.approx(1.2, abs=0.35)
    assert eff["scale"] == pytest.approx(0.7, abs=0.08)
    assert eff["noise_source"] == "repeats"
    assert eff["noise"] == pytest.approx(0.3, abs=0.1)
    assert model.provenance["rater_rounds"] == 2


def test_two_biased_calibrators_combined_beat_either_alone(
    calibrator, sample_features: Sampler
) -> None:
    """30 grades each (noise 0.5) from a harsh-and-stretched and a lenient-and-compressed
    calibrator: the model with rater effects on all 60 ranks a fresh held-out set (true
    cost) better than either calibrator's model alone (by ≥ 0.01 in ρ) and better than
    pooling the raw grades."""
    rng = np.random.default_rng(4)
    F_a, F_b = sample_features(rng, 30), sample_features(rng, 30)
    y_a = _grades(calibrator.true_grade(F_a), rng, -1.5, 1.1, 0.5)
    y_b = _grades(calibrator.true_grade(F_b), rng, 2.0, 0.8, 0.5)
    both = LabelSet(
        np.vstack([F_a, F_b]),
        np.concatenate([y_a, y_b]),
        raters=["harsh"] * 30 + ["lenient"] * 30,
        trajectory_ids=np.arange(60),
    )
    F_test = sample_features(np.random.default_rng(99), 2000)
    truth = calibrator.true_grade(F_test)

    def rho(model) -> float:
        return float(stats.spearmanr(model.predict_grade(F_test), truth).statistic)

    alone = [
        rho(train_cost_model(both.select_raters([r]), config=FAST, seed=0))
        for r in ("harsh", "lenient")
    ]
    pooled = rho(train_cost_model(both, config=FAST, seed=0))
    combined = rho(train_with_rater_effects(both, config=FAST, seed=0))
    assert combined > max(alone) + 0.01, (combined, alone)
    assert combined > pooled, (combined, pooled)
