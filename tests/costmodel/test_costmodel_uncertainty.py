"""Ensemble spread, badness and the uncertainty penalty for the tuner."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.costmodel import CostModel, LabelSet, TrainConfig, train_cost_model


@pytest.fixture(scope="module")
def model() -> CostModel:
    rng = np.random.default_rng(0)
    F = rng.uniform(0.0, 1.0, size=(200, 2))
    grades = 10.0 - 4.0 * F[:, 0] - 4.0 * F[:, 1] ** 2
    labels = LabelSet(F, grades, trajectory_ids=np.arange(200))
    return train_cost_model(labels, config=TrainConfig(ensemble=5, max_epochs=1500), seed=2)


def test_badness_is_ten_minus_mean_grade(model: CostModel) -> None:
    F = np.array([[0.1, 0.2], [0.8, 0.9], [0.5, 0.5]])
    mean, std = model.predict_with_uncertainty(F)
    np.testing.assert_allclose(mean, model.predict_members(F).mean(axis=0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(model.badness(F), 10.0 - mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        model.badness(F, uncertainty_penalty=2.0), 10.0 - mean + 2.0 * std, rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(mean, 10.0 - 4.0 * F[:, 0] - 4.0 * F[:, 1] ** 2, atol=0.4)
    assert mean[0] > mean[2] > mean[1]


def test_spread_is_measured_on_the_grade_scale(model: CostModel) -> None:
    F = np.array([[0.5, 0.5], [6.0, 6.0], [-3.0, -3.0]])
    members = model.predict_members(F)
    _, std = model.predict_with_uncertainty(F)
    np.testing.assert_allclose(std, np.clip(members, 0.0, 10.0).std(axis=0), rtol=0, atol=1e-12)
    assert np.all(std <= members.std(axis=0) + 1e-12)
    # Far outside the data the members leave the scale; only their on-scale spread counts.
    off_scale = np.any((members < 0.0) | (members > 10.0), axis=0)
    assert off_scale[1:].all()
    assert np.all(std[1:] < members.std(axis=0)[1:])


def test_members_disagree_more_far_from_the_data(model: CostModel) -> None:
    inside = np.random.default_rng(1).uniform(0.0, 1.0, size=(200, 2))
    # Beyond the graded range of f0 (up to 1) yet with grades inside the scale (about 1–4).
    outside = np.column_stack([1.6 + 0.6 * inside[:, 0], 0.3 * inside[:, 1]])
    assert np.all(model.predict_with_uncertainty(inside).std >= 0.0)
    assert np.median(model.predict_with_uncertainty(outside).std) > 3.0 * np.median(
        model.predict_with_uncertainty(inside).std
    )


def test_single_feature_vector_is_accepted(model: CostModel) -> None:
    grade = model.predict_grade(np.array([0.2, 0.3]))
    assert grade.shape == (1,)
    np.testing.assert_array_equal(grade, model.predict_grade(np.array([[0.2, 0.3]])))


def test_badness_keeps_ordering_beyond_the_graded_range() -> None:
    """A grade that saturates (0 for everything past f0 = 0.5) is flat beyond the data;
    the graded-range excess orders those responses: further beyond is worse."""
    rng = np.random.default_rng(3)
    F = rng.uniform(0.0, 1.0, size=(200, 2))
    grades = np.clip(10.0 - 20.0 * F[:, 0], 0.0, 10.0) - 2.0 * F[:, 1]
    labels = LabelSet(F, np.clip(grades, 0.0, 10.0), trajectory_ids=np.arange(200))
    model = train_cost_model(labels, config=TrainConfig(ensemble=3, max_epochs=600), seed=1)
    reach = model.graded_range
    assert reach is not None and model.record is not None
    np.testing.assert_allclose(reach.upper, F[model.record.split == 0].max(axis=0))
    inside = np.array([[0.2, 0.5], [0.9, 0.9]])
    mean, _ = model.predict_with_uncertainty(inside)
    np.testing.assert_allclose(model.badness(inside), 10.0 - mean, rtol=0, atol=1e-12)
    beyond = np.array([[2.0, 0.5], [4.0, 0.5], [8.0, 0.5], [8.0, 3.0]])
    cost = model.badness(beyond)
    assert np.all(np.diff(cost) > 0.1)  # strictly worse the further out, in either feature
    flat = 10.0 - model.predict_grade(beyond)
    assert np.ptp(flat[:3]) < np.ptp(cost[:3])  # the networks alone barely tell them apart
    again = CostModel.from_bytes(model.to_bytes())
    np.testing.assert_array_equal(again.badness(beyond), cost)  # saved with the artifact


def test_models_saved_before_the_graded_range_score_as_before(model: CostModel) -> None:
    from dataclasses import replace

    old = CostModel.from_bytes(replace(model, graded_range=None).to_bytes())
    assert old.graded_range is None
    far = np.array([[5.0, 5.0]])
    np.testing.assert_allclose(old.badness(far), 10.0 - old.predict_grade(far), atol=1e-12)
