"""Resolution among good responses (ρ on the best quartile) and the label-synthesis notice."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpctune.costmodel import CostModel, LabelSet, SplitMetrics, TrainConfig, train_cost_model
from mpctune.costmodel.metrics import split_metrics, top_spearman


def test_top_spearman_sees_a_model_that_is_flat_at_the_top() -> None:
    rng = np.random.default_rng(0)
    given = rng.uniform(0.0, 10.0, 400)
    # Right order overall, but every response in the best quartile predicted alike (+ noise).
    cut = np.quantile(given, 0.75)
    flat = np.where(given >= cut, cut + 0.01 * rng.standard_normal(400), given)
    m = split_metrics(flat, given)
    assert m.spearman > 0.9
    assert abs(m.spearman_top) < 0.25
    assert m.n_top == 100
    assert split_metrics(given, given).spearman_top == pytest.approx(1.0)


def test_top_spearman_edge_cases() -> None:
    assert math.isnan(top_spearman(np.arange(4.0), np.arange(4.0))[0])  # one label on top
    rho, n_top = top_spearman(np.zeros(0), np.zeros(0))
    assert math.isnan(rho) and n_top == 0
    with pytest.raises(ValueError, match="fraction"):
        top_spearman(np.arange(5.0), np.arange(5.0), fraction=0.0)


def test_metrics_round_trip_and_old_documents_load() -> None:
    m = SplitMetrics(10, 0.5, 0.4, 0.9, spearman_top=0.7, n_top=3)
    assert SplitMetrics.from_dict(m.to_dict()) == m
    old = SplitMetrics.from_dict({"n": 3, "rmse": 1.0, "mae": 1.0, "spearman": 0.5})
    assert math.isnan(old.spearman_top) and old.n_top == 0


def test_label_synthesis_is_announced_with_its_count() -> None:
    rng = np.random.default_rng(1)
    F = rng.uniform(size=(60, 2))
    kinds = ["human"] * 40 + ["synthetic"] * 20
    labels = LabelSet(F, 10 * (1 - F.mean(axis=1)), kinds=kinds, weights=[1.0] * 40 + [0.3] * 20)
    config = TrainConfig(ensemble=1, max_epochs=30)
    model = train_cost_model(labels, config=config, seed=0)
    notice = model.provenance["label_synthesis"]
    assert notice["active"] is True and notice["n_synthetic"] == 20
    assert notice["weight"] == pytest.approx(6.0)
    assert "20 synthetic labels" in notice["message"] and "40 human" in notice["message"]
    assert model.metrics["test"].n_top >= 1
    loaded = CostModel.from_bytes(model.to_bytes())
    assert loaded.provenance["label_synthesis"] == notice
    assert loaded.metrics["train"].spearman_top == pytest.approx(
        model.metrics["train"].spearman_top, nan_ok=True
    )
    off = train_cost_model(
        labels, config=TrainConfig(ensemble=1, max_epochs=30, use_synthetic=False), seed=0
    )
    assert off.provenance["label_synthesis"]["active"] is False
    assert "off" in off.provenance["label_synthesis"]["message"]
