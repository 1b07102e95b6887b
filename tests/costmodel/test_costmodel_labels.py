"""Validation of label sets and comparisons: bad data is refused with a clear message."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.costmodel import Comparisons, FeatureSetRecord, LabelSet
from mpctune.errors import InvalidInputError
from mpctune.features import EXTENDED, PAPER_8


def _features(n: int = 4, width: int = 3) -> np.ndarray:
    return np.arange(n * width, dtype=float).reshape(n, width) / 10.0


def test_valid_label_set_has_defaults() -> None:
    labels = LabelSet(_features(), [1.0, 5.0, 10.0, 0.0])
    assert len(labels) == 4 and labels.n_features == 3
    assert labels.raters.tolist() == ["unknown"] * 4
    assert labels.kinds.tolist() == ["human"] * 4
    np.testing.assert_array_equal(labels.weights, np.ones(4))
    assert labels.feature_set.names == ("f0", "f1", "f2")


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_features_are_refused(bad: float) -> None:
    F = _features()
    F[2, 1] = bad
    with pytest.raises(InvalidInputError, match=r"NaN or inf .* row 2"):
        LabelSet(F, np.full(4, 5.0))


@pytest.mark.parametrize("grade", [-0.1, 10.01, np.nan])
def test_grades_out_of_range_are_refused(grade: float) -> None:
    with pytest.raises(InvalidInputError, match="grades"):
        LabelSet(_features(), [1.0, 2.0, grade, 3.0])


def test_empty_set_is_refused() -> None:
    with pytest.raises(InvalidInputError, match="empty"):
        LabelSet(np.zeros((0, 3)), np.zeros(0))


def test_shape_mismatches_are_refused() -> None:
    with pytest.raises(InvalidInputError, match=r"grades must have shape \(4,\)"):
        LabelSet(_features(), [1.0, 2.0, 3.0])
    with pytest.raises(InvalidInputError, match="raters"):
        LabelSet(_features(), np.ones(4), raters=["a", "b"])
    with pytest.raises(InvalidInputError, match=r"\(n, l\) matrix"):
        LabelSet(np.ones(4), np.ones(4))
    with pytest.raises(InvalidInputError, match="8 features"):
        LabelSet(_features(width=3), np.ones(4), feature_set=PAPER_8)


def test_bad_kinds_and_weights_are_refused() -> None:
    with pytest.raises(InvalidInputError, match="kinds"):
        LabelSet(_features(), np.ones(4), kinds=["human", "robot", "human", "human"])
    with pytest.raises(InvalidInputError, match="weights"):
        LabelSet(_features(), np.ones(4), weights=[1.0, -1.0, 1.0, 1.0])


def test_select_raters_keeps_synthetic_and_refuses_unknown() -> None:
    labels = LabelSet(
        _features(),
        [1.0, 2.0, 3.0, 4.0],
        raters=["ann", "bob", "ann", "model"],
        kinds=["human", "human", "human", "synthetic"],
    )
    np.testing.assert_array_equal(labels.select_raters(["ann"]).grades, [1.0, 3.0, 4.0])
    np.testing.assert_array_equal(
        labels.select_raters(["ann"], keep_synthetic=False).grades, [1.0, 3.0]
    )
    with pytest.raises(InvalidInputError, match="no labels"):
        labels.select_raters(["carl"], keep_synthetic=False)


def test_feature_set_record_matches_definitions() -> None:
    record = FeatureSetRecord.of(EXTENDED)
    assert record.matches(EXTENDED)
    assert not record.matches(PAPER_8)
    assert record.resolve() == EXTENDED
    restored = FeatureSetRecord.from_dict(record.to_dict())
    assert restored.matches(EXTENDED) and restored.matches(record)


def test_comparisons_validation_and_targets() -> None:
    F = _features()
    comps = Comparisons(F, [[0, 1], [2, 3], [1, 3]], ["a", "b", "tie"])
    np.testing.assert_array_equal(comps.targets(), [1.0, 0.0, 0.5])
    with pytest.raises(InvalidInputError, match="itself"):
        Comparisons(F, [[1, 1]], ["a"])
    with pytest.raises(InvalidInputError, match="indices"):
        Comparisons(F, [[0, 4]], ["a"])
    with pytest.raises(InvalidInputError, match="outcomes"):
        Comparisons(F, [[0, 1]], ["left"])
    with pytest.raises(InvalidInputError, match="non-empty"):
        Comparisons(F, np.zeros((0, 2)), [])
