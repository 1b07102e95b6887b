"""Simulated calibrators: hidden costs, grades, preferences, distinct presets."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.stats import spearmanr

from mpctune.errors import InvalidInputError
from mpctune.expert import CALIBRATORS, Penalty, SimulatedCalibrator
from mpctune.features import EXTENDED, PAPER_8


def random_features(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    F = np.zeros((n, EXTENDED.size))
    for j, name in enumerate(EXTENDED.names):
        hi = {"s": 4.0, "%": 60.0, "10 %": 8.0}[EXTENDED.units[j]]
        if name.endswith("iae"):
            hi = 1.5
        F[:, j] = rng.uniform(0.0, hi, n)
    return F


F = random_features(300, 0)


def test_presets_are_several_and_distinct() -> None:
    assert {"balanced", "boost_focused", "egr_focused", "smoothness_focused"} <= set(CALIBRATORS)
    grades = np.array([c.true_grade(F) for c in CALIBRATORS.values()])
    rho = spearmanr(grades.T).statistic
    off_diagonal = rho[~np.eye(len(CALIBRATORS), dtype=bool)]
    assert np.all(off_diagonal < 0.97)
    assert spearmanr(grades[1], grades[2]).statistic < 0.8  # boost- vs EGR-focused


@pytest.mark.parametrize("name", sorted(CALIBRATORS))
def test_grades_lie_in_range_and_cost_is_monotone(name: str) -> None:
    cal = CALIBRATORS[name]
    g = cal.true_grade(F)
    assert np.all((g > 0.0) & (g <= 10.0))
    assert_allclose(cal.true_badness(F), 10.0 - g)
    # Making any feature worse never improves the grade; a weighted one makes it worse.
    for j, feat in enumerate(EXTENDED.names):
        worse = F.copy()
        worse[:, j] += 5.0
        assert np.all(cal.hidden_cost(worse) >= cal.hidden_cost(F) - 1e-12)
        if feat in cal.penalties and cal.penalties[feat].weight > 0:
            assert np.mean(cal.hidden_cost(worse) > cal.hidden_cost(F)) > 0.5
    perfect = np.zeros((1, EXTENDED.size))
    assert cal.true_grade(perfect)[0] == 10.0


def test_boost_focused_cares_more_about_boost() -> None:
    boost, egr = CALIBRATORS["boost_focused"], CALIBRATORS["egr_focused"]
    base = np.zeros((1, EXTENDED.size))
    slow_boost = base.copy()
    slow_boost[0, EXTENDED.index("y1_settling_time")] = 3.0
    slow_egr = base.copy()
    slow_egr[0, EXTENDED.index("y2_settling_time")] = 3.0
    assert boost.true_grade(slow_boost)[0] < boost.true_grade(slow_egr)[0]
    assert egr.true_grade(slow_egr)[0] < egr.true_grade(slow_boost)[0]


def test_noise_bias_and_resolution() -> None:
    cal = CALIBRATORS["balanced"].with_noise(0.5, bias=1.0)
    mild = 0.2 * random_features(2000, 1)  # mostly mid-range grades
    g1 = cal.grade(mild, np.random.default_rng(3))
    g2 = cal.grade(mild, np.random.default_rng(3))
    assert_allclose(g1, g2)  # reproducible by seed
    assert np.all((g1 >= 0.0) & (g1 <= 10.0))
    inner = (cal.true_grade(mild) > 2.0) & (cal.true_grade(mild) < 8.0)
    assert inner.sum() > 200
    resid = (g1 - cal.true_grade(mild))[inner]
    assert abs(resid.mean() - 1.0) < 0.15 and abs(resid.std() - 0.5) < 0.1
    noiseless = CALIBRATORS["balanced"].with_noise(0.0)
    assert_allclose(noiseless.grade(F, np.random.default_rng(0)), noiseless.true_grade(F))
    strict = CALIBRATORS["strict"]
    g = strict.grade(F, np.random.default_rng(0))
    assert_allclose(g * 2, np.round(g * 2))  # half points


def test_prefer_follows_true_grades() -> None:
    cal = CALIBRATORS["balanced"]
    Fa, Fb = F[:150], F[150:]
    out = cal.prefer(Fa, Fb, np.random.default_rng(0))
    assert set(out) <= {"a", "b", "tie"}
    diff = cal.true_grade(Fa) - cal.true_grade(Fb)
    clear = np.abs(diff) > 1.0
    assert np.all(out[clear & (diff > 0)] == "a")
    assert np.all(out[clear & (diff < 0)] == "b")
    same = cal.prefer(Fa, Fa, np.random.default_rng(0))
    assert np.mean(same == "tie") > 0.6


def test_other_feature_sets_and_bad_input() -> None:
    cal = CALIBRATORS["balanced"]
    # On PAPER_8 only the eight paper features count.
    g8 = cal.true_grade(F[:, :8], feature_set=PAPER_8)
    assert np.all(g8 >= cal.true_grade(F) - 1e-12)
    with pytest.raises(InvalidInputError):
        cal.true_grade(F[:, :5])
    with pytest.raises(InvalidInputError):
        cal.true_grade(np.full((2, EXTENDED.size), np.nan))
    with pytest.raises(InvalidInputError):
        SimulatedCalibrator("x", "y", {"nope": Penalty(1.0, 1.0)})
    with pytest.raises(InvalidInputError):
        Penalty(1.0, 0.0)


def test_description_is_json_ready() -> None:
    import json

    d = json.loads(json.dumps(CALIBRATORS["strict"].to_dict()))
    assert d["name"] == "strict" and d["blend"] == 4.0 and d["resolution"] == 0.5
    assert d["penalties"]["y1_overshoot"]["scale"] == 20.0
