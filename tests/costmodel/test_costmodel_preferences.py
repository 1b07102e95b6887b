"""Pairwise preferences trained beside grades improve a small grade set's ranking."""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import stats

from mpctune.costmodel import Comparisons, LabelSet, TrainConfig, train_cost_model

CONFIG = TrainConfig(ensemble=3, max_epochs=1500, patience=200)


def _held_out_rho(model: Any, calibrator: Any, F_test: np.ndarray) -> float:
    return float(stats.spearmanr(model.predict_grade(F_test), calibrator.true_grade(F_test))[0])


def test_preferences_improve_held_out_rank_correlation(calibrator, sample_features) -> None:
    gains = []
    for seed in range(4):
        rng = np.random.default_rng(seed)
        F = sample_features(rng, 12)  # a dozen grades: too few on their own
        labels = LabelSet(F, calibrator.grade(F, rng), trajectory_ids=np.arange(12))
        F_pairs = sample_features(rng, 120)
        pairs = np.array([(a, b) for a, b in rng.integers(0, 120, (320, 2)) if a != b])
        outcomes = calibrator.prefer(F_pairs[pairs[:, 0]], F_pairs[pairs[:, 1]], rng)
        comparisons = Comparisons(F_pairs, pairs, outcomes)
        F_test = sample_features(rng, 1500)
        grades_only = train_cost_model(labels, config=CONFIG, seed=seed)
        with_pairs = train_cost_model(labels, comparisons=comparisons, config=CONFIG, seed=seed)
        gains.append(
            _held_out_rho(with_pairs, calibrator, F_test)
            - _held_out_rho(grades_only, calibrator, F_test)
        )
        assert with_pairs.provenance["n_comparisons"] == len(comparisons)
        assert with_pairs.metrics["train"].n_pairs == len(comparisons)
    assert np.mean(gains) > 0.03
    assert sum(g > 0 for g in gains) >= 3


def test_comparisons_on_labels_follow_the_label_split(calibrator, sample_features) -> None:
    rng = np.random.default_rng(3)
    F = sample_features(rng, 100)
    labels = LabelSet(F, calibrator.grade(F, rng), trajectory_ids=np.arange(100))
    pairs = np.array([(a, b) for a, b in rng.integers(0, 100, (300, 2)) if a != b])
    outcomes = calibrator.prefer(F[pairs[:, 0]], F[pairs[:, 1]], rng)
    comparisons = Comparisons.on_labels(labels, pairs, outcomes)
    model = train_cost_model(labels, comparisons=comparisons, config=CONFIG, seed=0)
    split = model.record.split  # type: ignore[union-attr]
    held_out = (split[pairs[:, 0]] > 0) | (split[pairs[:, 1]] > 0)
    counts = {name: model.metrics[name].n_pairs for name in ("train", "dev", "test")}
    assert counts["train"] == int(np.sum(~held_out))
    assert counts["dev"] + counts["test"] == int(np.sum(held_out))
    # Pair accuracy on the held-out comparisons: ties count half, so chance is about 0.5.
    assert model.metrics["test"].pair_accuracy > 0.75


def test_preferences_alone_order_responses(calibrator, sample_features) -> None:
    """A tied-grade set carries no ranking; comparisons supply it (ties as 0.5 targets)."""
    rng = np.random.default_rng(4)
    F = sample_features(rng, 150)
    labels = LabelSet(F[:10], np.full(10, 5.0))
    pairs = np.array([(a, b) for a, b in rng.integers(0, 150, (600, 2)) if a != b])
    outcomes = calibrator.prefer(F[pairs[:, 0]], F[pairs[:, 1]], rng)
    assert np.any(outcomes == "tie")
    model = train_cost_model(
        labels, comparisons=Comparisons(F, pairs, outcomes), config=CONFIG, seed=0
    )
    F_test = sample_features(rng, 1000)
    assert _held_out_rho(model, calibrator, F_test) > 0.7


def test_comparisons_on_labels_survive_rater_selection(calibrator, sample_features) -> None:
    rng = np.random.default_rng(5)
    F = sample_features(rng, 60)
    raters = np.where(np.arange(60) < 30, "ann", "bob")
    labels = LabelSet(F, calibrator.grade(F, rng), raters=raters, trajectory_ids=np.arange(60))
    pairs = np.array([(a, b) for a, b in rng.integers(0, 60, (80, 2)) if a != b])
    outcomes = calibrator.prefer(F[pairs[:, 0]], F[pairs[:, 1]], rng)
    comparisons = Comparisons.on_labels(labels, pairs, outcomes, raters=raters[pairs[:, 0]])
    config = TrainConfig(ensemble=1, max_epochs=50, raters=("ann",))
    model = train_cost_model(labels, comparisons=comparisons, config=config, seed=0)
    assert model.provenance["n_comparisons"] == int(np.sum(raters[pairs[:, 0]] == "ann"))
    assert model.provenance["training_set"]["raters"] == {"ann": 30}
