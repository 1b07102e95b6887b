"""The refinement's knobs, trust region, gap model, proposal choice and evidence rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpctune.errors import InvalidInputError
from mpctune.mpc import random_weights
from mpctune.refine.update import (
    Evidence,
    GapModel,
    beats_incumbent,
    choose_next,
    comparison_delta,
    expected_improvement,
)
from mpctune.tuning.knobs import KNOB_NAMES, N_KNOBS, TrustRegion, apply_knobs, calmer


def test_knobs_move_the_weights_they_name_and_keep_definiteness() -> None:
    base = random_weights(np.random.default_rng(2))
    same = apply_knobs(base, np.zeros(N_KNOBS))
    for name in ("P", "Q", "R"):
        np.testing.assert_allclose(getattr(same, name), getattr(base, name))
    calm = apply_knobs(base, calmer(2.0))
    np.testing.assert_allclose(calm.R, 2.0 * base.R)
    np.testing.assert_allclose(calm.Q, base.Q)
    np.testing.assert_allclose(calm.P, base.P)
    a = np.zeros(N_KNOBS)
    a[KNOB_NAMES.index("q_f_egr")] = math.log(4.0)
    a[KNOB_NAMES.index("r_vgt")] = math.log(0.5)
    a[KNOB_NAMES.index("terminal_scale")] = math.log(3.0)
    w = apply_knobs(base, a)
    # a diagonal entry moves by its knob's factor, an off-diagonal one by the mean of two
    assert w.Q[3, 3] == pytest.approx(4.0 * base.Q[3, 3])
    assert w.Q[0, 3] == pytest.approx(2.0 * base.Q[0, 3])
    assert w.Q[0, 0] == pytest.approx(base.Q[0, 0])
    assert w.R[2, 2] == pytest.approx(0.5 * base.R[2, 2])
    assert w.R[1, 1] == pytest.approx(base.R[1, 1])
    np.testing.assert_allclose(w.P, 3.0 * base.P)
    rng = np.random.default_rng(0)
    for _ in range(20):  # any setting of a random base gives valid weights (P, Q ⪰ 0, R ≻ 0)
        w = apply_knobs(random_weights(rng), rng.uniform(-2, 2, N_KNOBS))
        assert np.linalg.eigvalsh(w.R).min() > 0
    with pytest.raises(InvalidInputError, match="knobs"):
        apply_knobs(base, [0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="knobs"):
        apply_knobs(base, [0.0, 0.0, 0.0, 0.0])


def test_no_weight_moves_by_more_than_the_trust_factor() -> None:
    trust = TrustRegion(3.0)
    base = random_weights(np.random.default_rng(4))
    rng = np.random.default_rng(5)
    for a in trust.candidates(rng, 64, around=np.zeros(N_KNOBS)):
        w = apply_knobs(base, a)
        for name in ("P", "Q", "R"):
            ratio = np.abs(getattr(w, name)) / np.maximum(np.abs(getattr(base, name)), 1e-300)
            assert ratio.max() <= 3.0 * (1 + 1e-9) and ratio.min() >= 1 / 3.0 * (1 - 1e-9)


def test_trust_region_candidates_stay_in_the_box() -> None:
    trust = TrustRegion(2.0)
    rng = np.random.default_rng(1)
    around = np.array([0.6, -0.6, 0.0, 0.3, 0.0, 0.0, -0.2, 0.1])
    cands = trust.candidates(rng, 40, around=around)
    assert cands.shape == (40, N_KNOBS)
    assert all(trust.contains(c) for c in cands)
    assert np.abs(cands).max() <= trust.radius + 1e-12
    # the first half refines about the incumbent (within half the radius), the rest explore
    assert np.abs(cands[:20] - around).max() <= 0.5 * trust.radius + 1e-12
    assert np.abs(cands[20:] - around).max() > 0.5 * trust.radius
    assert not trust.contains(np.full(N_KNOBS, 1.01 * trust.radius))
    with pytest.raises(InvalidInputError, match="trust_factor"):
        TrustRegion(1.0)


def test_gap_model_learns_the_twins_offset_and_is_sure_only_near_data() -> None:
    radius = math.log(2.0)
    empty = GapModel.fit([], radius=radius)
    mu, sd = empty.predict(np.zeros((1, N_KNOBS)))
    assert mu[0] == 0.0 and sd[0] == pytest.approx(1.0)
    # the bench grades 1.5 points below the twin's prediction, wherever it ran
    points = [np.zeros(N_KNOBS), 0.5 * np.eye(N_KNOBS)[0], 0.5 * np.eye(N_KNOBS)[1]]
    ev = [Evidence(p, twin_grade=6.0, bench_grade=4.5, noise_std=0.3) for p in points]
    gap = GapModel.fit(ev, radius=radius)
    mu, sd = gap.predict(np.vstack([points[0], np.full(N_KNOBS, 3.0)]))
    assert mu[0] == pytest.approx(-1.5, abs=0.05)
    assert mu[1] == pytest.approx(-1.5, abs=0.05)  # far away: the constant part remains
    assert sd[0] < 0.3 < sd[1]


def test_choice_is_safe_untried_and_none_without_expected_improvement() -> None:
    radius = math.log(2.0)
    cands = np.zeros((4, N_KNOBS))
    cands[:, 0] = [0.0, 0.3, 0.6, -0.3]
    twin = np.array([5.0, 5.5, 9.0, 5.2])
    safe = np.array([True, True, False, True])  # the best-looking one is unsafe
    gap = GapModel.fit([], radius=radius)
    kwargs = dict(incumbent=cands[0], incumbent_twin_grade=5.0, radius=radius)
    choice = choose_next(cands, twin, safe, gap, tried=cands[:1], min_improvement=0.05, **kwargs)
    assert choice.index == 1 and choice.reason == "expected improvement"
    assert choice.predicted == pytest.approx(5.5)
    none = choose_next(
        cands,
        twin,
        np.array([True, False, False, False]),
        gap,
        tried=cands[:1],
        min_improvement=0.05,
        **kwargs,
    )
    assert none.index is None and none.reason == "no safe candidate"
    # the bench said so at the incumbent and its neighbours: nothing left to expect
    sure = GapModel.fit(
        [Evidence(c, 5.0, 5.0, 0.05) for c in cands],
        radius=radius,
    )
    flat = choose_next(
        cands,
        np.full(4, 5.0),
        np.ones(4, bool),
        sure,
        tried=cands[:1],
        min_improvement=0.05,
        **kwargs,
    )
    assert flat.index is None and flat.reason == "no expected improvement"
    assert expected_improvement(np.array([1.0]), np.array([1e-9]), 0.0)[0] == pytest.approx(1.0)


def test_the_incumbent_changes_only_on_evidence() -> None:
    assert not beats_incumbent([6.0], [5.9], noise_std=0.4)  # within the noise
    assert beats_incumbent([6.0], [5.0], noise_std=0.4)  # beyond one standard error
    assert beats_incumbent([6.0], [5.9], noise_std=0.4, preferred=1)  # and the comparison says
    assert beats_incumbent([], [], noise_std=0.4, preferred=1)  # a comparison alone
    assert not beats_incumbent([4.0], [5.0], noise_std=0.4, preferred=1)  # grades say no
    assert not beats_incumbent([7.0], [5.0], noise_std=0.4, preferred=-1)  # compared worse
    assert not beats_incumbent([], [5.0], noise_std=0.4)
    assert not beats_incumbent([], [], noise_std=0.4, preferred=0)  # a tie is no evidence
    # ... unless the session leaves a tie to the twin and the twin predicts better
    assert beats_incumbent([], [], noise_std=0.4, tied=True, twin_gain=0.3)
    assert not beats_incumbent([], [], noise_std=0.4, tied=True, twin_gain=-0.3)
    assert not beats_incumbent([4.0], [5.0], noise_std=0.4, tied=True, twin_gain=0.3)
    assert not beats_incumbent([], [], noise_std=0.4, preferred=-1, tied=True, twin_gain=0.3)


def test_a_comparison_keeps_the_twins_difference_only_when_it_agrees() -> None:
    assert comparison_delta(0.8, 1, 0.25) == 0.8
    assert comparison_delta(-0.3, 1, 0.25) == 0.25  # the twin said worse, the bench better
    assert comparison_delta(0.8, -2, 0.25) == -0.25
    assert comparison_delta(-0.8, -1, 0.25) == -0.8
    assert comparison_delta(0.8, 0, 0.25) == 0.0
