"""Training the ensemble: ranking quality, determinism, splits by response, early stopping."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from scipy import stats

from mpctune.costmodel import HIDDEN, LabelSet, TrainConfig, train_cost_model
from mpctune.costmodel.split import DEV, TEST, TRAIN, split_labels
from mpctune.errors import InvalidInputError

Sampler = Callable[[np.random.Generator, int], np.ndarray]
FAST = TrainConfig(ensemble=3, max_epochs=1500, patience=150)


def _graded(calibrator: Any, sample: Sampler, n: int, seed: int) -> LabelSet:
    rng = np.random.default_rng(seed)
    F = sample(rng, n)
    return LabelSet(F, calibrator.grade(F, rng), trajectory_ids=np.arange(n), raters="cal")


def test_few_hundred_grades_rank_held_out_responses(calibrator, sample_features) -> None:
    labels = _graded(calibrator, sample_features, 300, seed=1)
    model = train_cost_model(labels, config=FAST, seed=0)
    F_test = sample_features(np.random.default_rng(99), 2000)
    rho = stats.spearmanr(model.predict_grade(F_test), calibrator.true_grade(F_test)).statistic
    assert rho >= 0.9
    assert model.metrics["test"].n == 45 and model.metrics["dev"].n == 45
    assert model.metrics["test"].rmse < 1.0  # grade points; label noise is 0.3
    assert model.metrics["test"].spearman > 0.8


def test_network_has_the_papers_shape(calibrator, sample_features) -> None:
    labels = _graded(calibrator, sample_features, 40, seed=2)
    model = train_cost_model(labels, config=TrainConfig(ensemble=2, max_epochs=50), seed=0)
    assert HIDDEN == (24, 8)
    assert model.state["W1"].shape == (2, 6, 24)
    assert model.state["W2"].shape == (2, 24, 8)
    assert model.state["W3"].shape == (2, 8, 1)
    assert model.n_members == 2


def test_same_seed_same_model_other_seed_other_model(calibrator, sample_features) -> None:
    labels = _graded(calibrator, sample_features, 80, seed=3)
    config = TrainConfig(ensemble=2, max_epochs=200)
    a = train_cost_model(labels, config=config, seed=5)
    b = train_cost_model(labels, config=config, seed=5)
    c = train_cost_model(labels, config=config, seed=6)
    F = sample_features(np.random.default_rng(0), 50)
    np.testing.assert_array_equal(a.predict_members(F), b.predict_members(F))
    assert not np.array_equal(a.predict_members(F), c.predict_members(F))
    assert a.provenance["seed"] == 5 and a.provenance["config"]["ensemble"] == 2


def test_repeats_of_one_response_stay_in_one_split() -> None:
    rng = np.random.default_rng(0)
    ids = np.repeat(np.arange(60), 3)  # every response graded three times
    labels = LabelSet(rng.uniform(size=(180, 2)), rng.uniform(0, 10, 180), trajectory_ids=ids)
    split = split_labels(labels, dev_fraction=0.2, test_fraction=0.2, rng=rng)
    for tid in range(60):
        assert np.unique(split[ids == tid]).size == 1
    assert {int(s) for s in np.unique(split)} == {TRAIN, DEV, TEST}
    assert np.sum(split == TEST) == 36  # 12 responses × 3 grades


def test_synthetic_labels_always_train_and_can_be_switched_off() -> None:
    rng = np.random.default_rng(1)
    kinds = np.where(np.arange(100) < 50, "human", "synthetic")
    labels = LabelSet(rng.uniform(size=(100, 2)), rng.uniform(0, 10, 100), kinds=kinds)
    split = split_labels(labels, dev_fraction=0.2, test_fraction=0.2, rng=rng)
    assert np.all(split[50:] == TRAIN)
    model = train_cost_model(
        labels, config=TrainConfig(ensemble=1, max_epochs=20, use_synthetic=False), seed=0
    )
    assert model.provenance["training_set"]["n_synthetic"] == 0
    assert sum(m.n for m in model.metrics.values()) == 50


def test_early_stopping_ends_before_the_epoch_budget(calibrator, sample_features) -> None:
    labels = _graded(calibrator, sample_features, 150, seed=4)
    config = TrainConfig(ensemble=2, max_epochs=20_000, patience=100, learning_rate=0.03)
    model = train_cost_model(labels, config=config, seed=0)
    assert model.provenance["epochs"] < 20_000


def test_rater_selection_trains_on_that_rater_only(calibrator, sample_features) -> None:
    rng = np.random.default_rng(5)
    F = sample_features(rng, 120)
    good = calibrator.grade(F, rng)
    contrarian = 10.0 - good  # a rater with the opposite taste
    labels = LabelSet(
        np.vstack([F, F]),
        np.concatenate([good, contrarian]),
        raters=["good"] * 120 + ["contrarian"] * 120,
        trajectory_ids=np.concatenate([np.arange(120), np.arange(120)]),
    )
    config = TrainConfig(ensemble=2, max_epochs=800, raters=("contrarian",))
    model = train_cost_model(labels, config=config, seed=0)
    F_test = sample_features(np.random.default_rng(7), 500)
    rho = stats.spearmanr(model.predict_grade(F_test), calibrator.true_grade(F_test)).statistic
    assert rho < -0.8
    assert model.provenance["training_set"]["raters"] == {"contrarian": 120}


def test_config_and_fractions_are_validated() -> None:
    with pytest.raises(InvalidInputError, match="ensemble"):
        TrainConfig(ensemble=0)
    with pytest.raises(InvalidInputError, match="fractions"):
        TrainConfig(dev_fraction=0.6, test_fraction=0.5)
    with pytest.raises(InvalidInputError, match="fractions"):
        split_labels(
            LabelSet(np.ones((3, 1)), np.ones(3)),
            dev_fraction=0.6,
            test_fraction=0.5,
            rng=np.random.default_rng(0),
        )


def test_grades_at_the_scale_ends_are_censored() -> None:
    """Grades of 0 say "this bad or worse": the censored model keeps ranking beyond them."""
    rng = np.random.default_rng(8)
    f = rng.uniform(0.0, 3.0, size=(150, 1))
    grades = np.clip(10.0 - 5.0 * f[:, 0], 0.0, 10.0)  # everything past f = 2 is graded 0
    labels = LabelSet(f, grades, trajectory_ids=np.arange(150))
    probe = np.array([[2.2], [2.6], [3.0]])
    config = TrainConfig(ensemble=2, max_epochs=1500)
    censored = train_cost_model(labels, config=config, seed=0).predict_grade(probe)
    plain = train_cost_model(labels, config=replace(config, censored=False), seed=0)
    assert np.all(np.diff(censored) < -0.5)  # still falling, below 0
    assert censored[-1] < -1.0
    np.testing.assert_allclose(plain.predict_grade(probe), 0.0, atol=0.5)  # flattened out
