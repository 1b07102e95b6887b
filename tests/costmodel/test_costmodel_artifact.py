"""The saved model is one self-describing artifact that loads back bit-identical predictions."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
import torch

from mpctune.costmodel import CostModel, LabelSet, TrainConfig, train_cost_model
from mpctune.errors import FeatureSetMismatchError, InvalidInputError
from mpctune.features import EXTENDED, PAPER_8, Features


@pytest.fixture(scope="module")
def model() -> CostModel:
    rng = np.random.default_rng(0)
    F = rng.gamma(1.3, 0.45, size=(120, len(EXTENDED.names)))
    grades = 10.0 * np.exp(-F[:, :4].sum(axis=1) / 2)
    labels = LabelSet(
        F,
        grades,
        raters=rng.choice(["ann", "bob"], 120),
        kinds=np.where(np.arange(120) < 100, "human", "synthetic"),
        trajectory_ids=np.arange(120),
        feature_set=EXTENDED,
    )
    return train_cost_model(labels, config=TrainConfig(ensemble=3, max_epochs=300), seed=11)


def test_bytes_round_trip_is_bit_identical(model: CostModel) -> None:
    F = np.random.default_rng(1).gamma(1.3, 0.45, size=(200, len(EXTENDED.names)))
    loaded = CostModel.from_bytes(model.to_bytes(), feature_set=EXTENDED)
    np.testing.assert_array_equal(loaded.predict_members(F), model.predict_members(F))
    assert loaded.metrics == model.metrics
    assert loaded.provenance == model.provenance
    assert loaded.feature_set.matches(EXTENDED)
    assert loaded.feature_set.resolve() == EXTENDED
    np.testing.assert_array_equal(loaded.record.predicted, model.record.predicted)  # type: ignore[union-attr]
    np.testing.assert_array_equal(loaded.record.raters, model.record.raters)  # type: ignore[union-attr]
    assert loaded.to_bytes() == CostModel.from_bytes(loaded.to_bytes()).to_bytes()


def test_file_round_trip(model: CostModel, tmp_path: Path) -> None:
    path = model.save(tmp_path / "cost.pt")
    loaded = CostModel.load(path)
    F = np.ones((3, len(EXTENDED.names)))
    np.testing.assert_array_equal(loaded.predict_grade(F), model.predict_grade(F))


def test_artifact_is_self_describing_plain_data(model: CostModel) -> None:
    payload = torch.load(io.BytesIO(model.to_bytes()), weights_only=True)
    assert payload["format"] == "mpctune-costmodel"
    assert set(payload["tensors"]) >= {"net.W1", "net.b3", "x_scaler.mean", "x_scaler.scale"}
    provenance = model.provenance
    assert provenance["seed"] == 11
    assert provenance["training_set"]["n_human"] == 100
    assert provenance["training_set"]["n_synthetic"] == 20
    assert {"torch", "numpy", "python"} <= set(provenance["versions"])
    assert provenance["config"]["ensemble"] == 3


def test_mismatched_feature_set_fails_clearly(model: CostModel) -> None:
    with pytest.raises(FeatureSetMismatchError, match=r"paper8|extended"):
        CostModel.from_bytes(model.to_bytes(), feature_set=PAPER_8)
    features = Features(values=np.zeros(len(PAPER_8.names)), feature_set=PAPER_8, failure=None)
    with pytest.raises(FeatureSetMismatchError):
        model.predict_grade(features)


def test_features_objects_of_the_right_set_are_scored(model: CostModel) -> None:
    values = np.full(len(EXTENDED.names), 0.3)
    features = Features(values=values, feature_set=EXTENDED, failure=None)
    np.testing.assert_array_equal(
        model.predict_grade([features, features]), model.predict_grade(np.vstack([values, values]))
    )


def test_wrong_width_and_garbage_are_refused(model: CostModel) -> None:
    with pytest.raises(InvalidInputError, match="columns"):
        model.predict_grade(np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match="NaN"):
        model.predict_grade(np.full((1, len(EXTENDED.names)), np.nan))
    with pytest.raises(InvalidInputError, match="artifact"):
        CostModel.from_bytes(b"not a model")
    buffer = io.BytesIO()
    torch.save({"format": "mpctune-costmodel", "format_version": 99}, buffer)
    with pytest.raises(InvalidInputError, match="format 99"):
        CostModel.from_bytes(buffer.getvalue())
