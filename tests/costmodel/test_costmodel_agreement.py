"""Agreement between raters (Krippendorff's α, ICC(2,1)) and self-consistency on repeats."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpctune.costmodel import LabelSet, agreement, icc_2_1
from mpctune.errors import InvalidInputError


def _labels_from_matrix(matrix: np.ndarray, raters: list[str]) -> LabelSet:
    """(raters × items) with NaN for missing → one label per graded cell."""
    r, i = np.nonzero(np.isfinite(matrix))
    return LabelSet(
        np.zeros((r.size, 1)),
        matrix[r, i],
        raters=[raters[k] for k in r],
        trajectory_ids=i,
    )


def test_icc_matches_shrout_fleiss_example() -> None:
    # Shrout & Fleiss (1979), Table 2: 6 targets × 4 judges; ICC(2,1) = 0.29.
    ratings = np.array(
        [[9, 2, 5, 8], [6, 1, 3, 2], [8, 4, 6, 8], [7, 1, 2, 6], [10, 5, 6, 9], [6, 2, 4, 7]],
        dtype=float,
    )
    np.testing.assert_allclose(icc_2_1(ratings), 0.2898, atol=5e-4)
    assert icc_2_1(np.array([[1.0, 1.0], [4.0, 4.0], [7.0, 7.0]])) == pytest.approx(1.0)


def test_krippendorff_interval_alpha_reference_example() -> None:
    # Krippendorff (2011), "Computing Krippendorff's alpha-reliability": 4 coders, 12 units
    # with missing values; interval α = 0.849.
    nan = np.nan
    matrix = np.array(
        [
            [1, 2, 3, 3, 2, 1, 4, 1, 2, nan, nan, nan],
            [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, nan, 3],
            [nan, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, nan],
            [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, nan],
        ]
    )
    result = agreement(_labels_from_matrix(matrix, ["A", "B", "C", "D"]))
    np.testing.assert_allclose(result.krippendorff_alpha, 0.849, atol=5e-4)
    assert result.raters == ("A", "B", "C", "D")
    assert result.n_items == 11  # unit 12 has a single value
    assert result.n_complete == 8  # units 2–9
    assert all(math.isnan(r.self_consistency) for r in result.per_rater)


def test_self_consistency_separates_steady_from_erratic_raters() -> None:
    rng = np.random.default_rng(0)
    truth = rng.uniform(0, 10, 30)
    items = np.concatenate([np.arange(30), np.arange(10)])  # 10 repeated probes each
    steady = np.clip(truth[items] + rng.normal(0, 0.2, 40), 0, 10)
    erratic = np.clip(truth[items] + rng.normal(0, 2.5, 40), 0, 10)
    labels = LabelSet(
        np.zeros((80, 1)),
        np.concatenate([steady, erratic]),
        raters=["steady"] * 40 + ["erratic"] * 40,
        trajectory_ids=np.concatenate([items, items]),
    )
    result = agreement(labels)
    by_name = {r.rater: r for r in result.per_rater}
    assert by_name["steady"].n_repeated == 10 and by_name["steady"].n_labels == 40
    assert by_name["steady"].self_consistency > 0.95
    assert by_name["erratic"].self_consistency < by_name["steady"].self_consistency - 0.1
    assert by_name["erratic"].repeat_rmse > 5 * by_name["steady"].repeat_rmse
    assert 0.0 < result.icc < 1.0 and 0.0 < result.krippendorff_alpha < 1.0
    assert result.to_dict()["per_rater"][0]["rater"] == "erratic"


def test_agreement_needs_identified_human_labels() -> None:
    with pytest.raises(InvalidInputError, match="trajectory ids"):
        agreement(LabelSet(np.zeros((3, 1)), [1.0, 2.0, 3.0]))
