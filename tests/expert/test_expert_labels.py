"""Label synthesis: monotone, outside the acceptable envelope, switchable, weighted."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.expert import CALIBRATORS, LabelSynthesis, fit_rule, synthesize_labels
from mpctune.features import EXTENDED, PAPER_8


def rated(n: int = 120, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    F = np.abs(rng.normal(0.0, 1.0, (n, EXTENDED.size))) * np.array(
        [10, 3, 1, 0.5, 10, 3, 1, 0.5, 1, 1, 1, 0.3, 0.3]
    )
    F[:, [2, 6]] += 0.5
    return F, CALIBRATORS["balanced"].true_grade(F)


def test_synthetic_labels_are_outside_the_acceptable_envelope() -> None:
    F, g = rated()
    cfg = LabelSynthesis(n=300, accept_grade=6.0)
    syn = synthesize_labels(F, np.random.default_rng(1), grades=g, config=cfg)
    assert len(syn) == 300 and syn.features.shape == (300, EXTENDED.size)
    envelope = F[g >= 6.0].max(axis=0)
    beyond = syn.features > envelope + 1e-12
    assert np.all(beyond.sum(axis=1) >= 1)  # every sample clearly outside in ≥ 1 feature
    assert np.all(syn.grades <= cfg.edge_grade + 1e-12) and np.all(syn.grades >= 0.0)
    assert_allclose(syn.weights, cfg.weight)
    assert syn.kind == "synthetic"


def test_by_default_synthetic_labels_start_two_spreads_beyond_the_envelope() -> None:
    # The envelope of a few dozen acceptable responses underestimates how far an acceptable
    # response reaches: the default keeps synthetic labels 2 spreads clear of it.
    F, g = rated()
    syn = synthesize_labels(F, np.random.default_rng(2), grades=g)
    rule, acceptable = fit_rule(F, g)
    assert LabelSynthesis().margin == 2.0
    assert_allclose(rule.thresholds, acceptable.max(axis=0) + 2.0 * rule.spreads)
    clear = syn.features >= acceptable.max(axis=0) + 2.0 * rule.spreads - 1e-9
    assert np.all(clear.any(axis=1))
    # A smaller margin moves the thresholds (and every synthetic label) toward the envelope.
    near, _ = fit_rule(F, g, config=LabelSynthesis(margin=0.5))
    assert np.all(near.thresholds < rule.thresholds)


def test_synthetic_grades_fall_monotonically_with_each_feature() -> None:
    F, g = rated()
    rule, _ = fit_rule(F, g)
    base = rule.thresholds[None, :] * 0.5
    for j in range(EXTENDED.size):
        path = np.repeat(base, 50, axis=0)
        path[:, j] = rule.thresholds[j] + np.linspace(0.0, 5.0, 50) * rule.spreads[j]
        grades = rule.grade(path)
        assert np.all(np.diff(grades) < 0.0)  # strictly decreasing beyond the threshold
        assert_allclose(grades[0], rule.edge_grade)
    # Pushing two features costs more than pushing one.
    two = base.copy()
    two[0, [0, 5]] = rule.thresholds[[0, 5]] + rule.spreads[[0, 5]]
    one = base.copy()
    one[0, 0] = rule.thresholds[0] + rule.spreads[0]
    assert rule.grade(two)[0] < rule.grade(one)[0]


def test_switch_off_and_reproducibility() -> None:
    F, g = rated()
    off = synthesize_labels(F, np.random.default_rng(0), grades=g, config=LabelSynthesis(False))
    assert len(off) == 0 and off.features.shape == (0, EXTENDED.size)
    a = synthesize_labels(F, np.random.default_rng(4), grades=g)
    b = synthesize_labels(F, np.random.default_rng(4), grades=g)
    assert_allclose(a.features, b.features, rtol=0, atol=0)


def test_caps_and_feature_sets() -> None:
    F, g = rated()
    syn = synthesize_labels(F[:, :8], np.random.default_rng(2), grades=g, feature_set=PAPER_8)
    assert syn.features.shape[1] == 8
    cap = 5.0 + PAPER_8.params.failure_penalty
    assert np.all(syn.features[:, [2, 6]] <= cap + 1e-12)
    assert np.all(syn.features[:, [0, 1, 3, 4, 5, 7]] <= 200.0 + 1e-12)
    # Without grades, every rated response counts as acceptable.
    rule_all, acceptable = fit_rule(F)
    assert acceptable.shape == F.shape
    assert np.all(rule_all.thresholds >= F.max(axis=0))


def test_bad_input_is_refused() -> None:
    F, g = rated()
    rng = np.random.default_rng(0)
    with pytest.raises(InvalidInputError):
        synthesize_labels(np.zeros((0, EXTENDED.size)), rng)
    with pytest.raises(InvalidInputError):
        synthesize_labels(np.where(F > 5, np.nan, F), rng)
    with pytest.raises(InvalidInputError):
        synthesize_labels(F, rng, grades=g[:-1])
    with pytest.raises(InvalidInputError, match=r"\[0, 10\]"):
        synthesize_labels(F, rng, grades=np.where(g > 5, np.nan, g))
    with pytest.raises(InvalidInputError):
        LabelSynthesis(weight=-1.0)


def test_nothing_is_synthesised_before_any_response_is_acceptable() -> None:
    # Synthetic grades reach edge_grade (3): with every rated grade below the acceptance
    # grade they would rank worse features above the rated ones and invert the ranking.
    F, _ = rated()
    poor = np.full(F.shape[0], 2.0)
    syn = synthesize_labels(F, np.random.default_rng(0), grades=poor)
    assert len(syn) == 0 and syn.features.shape == (0, EXTENDED.size)
    one_good = poor.copy()
    one_good[0] = 7.0
    assert len(synthesize_labels(F, np.random.default_rng(0), grades=one_good)) > 0
