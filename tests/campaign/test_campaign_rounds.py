"""Round logic: what is proposed, how the budget is split, when to stop, what is delivered."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from mpctune.campaign import (
    ITEM_ORDER,
    EvidenceConfig,
    Ledger,
    ProposalConfig,
    RegionCandidates,
    RoundSummary,
    StoppingRule,
    champion,
    deliver,
    pair_accuracy,
    propose_round,
    region_need,
    split_budget,
    stage_plan,
    stop_reason,
)
from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights


class FakeModel:
    """Grade = 10 − f0 − f1; ensemble spread = f2 (a known, readable model)."""

    def __init__(self) -> None:
        self.provenance: dict[str, object] = {}  # no rater effects

    def predict_with_uncertainty(self, F):
        F = np.atleast_2d(np.asarray(F, dtype=float))
        return 10.0 - F[:, 0] - F[:, 1], F[:, 2].copy()

    def predict_grade(self, F):
        return self.predict_with_uncertainty(F)[0]


MODEL = FakeModel()


def _weights(k: int) -> Weights:
    return Weights(np.eye(4) * (1 + k), np.eye(4), np.eye(3))


def _cands(region: int, F: np.ndarray) -> RegionCandidates:
    mean, std = MODEL.predict_with_uncertainty(F)
    n = F.shape[0]
    return RegionCandidates(
        region,
        tuple(_weights(k) for k in range(n)),
        F,
        ("tuned",) + ("local",) * (n - 1),
        mean,
        std,
    )


# Candidates of region 0: row 0 best mean but uncertain; row 1 nearly as good and sure;
# row 2 good with the largest spread; row 3 poor.
F0 = np.array(
    [
        [0.0, 0.5, 0.4],
        [0.5, 0.2, 0.05],
        [0.9, 0.0, 0.9],
        [6.0, 2.0, 0.1],
        [0.8, 0.3, 0.2],
        [5.0, 3.0, 0.3],
    ]
)


def _ledger_with_champion(region: int, features: list[float], grade: float) -> Ledger:
    ledger = Ledger()
    key = ledger.add_response(region, _weights(9), np.array(features), round=0, source="cold")
    ledger.add_grade(key, grade, rater="cal", round=0)
    return ledger


def test_first_items_compare_the_optimistic_pick_with_the_champion_then_grade_it() -> None:
    ledger = _ledger_with_champion(0, [2.0, 2.0, 0.0], 6.0)
    cands = _cands(0, F0)
    plan = propose_round([cands], ledger, MODEL, 6, ProposalConfig(kappa_up=0.5))
    kinds = [(p.kind, p.reason) for p in plan.proposals]
    assert kinds == list(ITEM_ORDER)
    ucb = cands.mean + 0.5 * cands.std
    first = plan.proposals[0]
    assert first.candidate == int(np.argmax(ucb)) and first.against == 0
    assert plan.proposals[1].candidate == first.candidate  # graded as well
    uncertain = [p.candidate for p in plan.proposals if p.reason == "uncertain"]
    assert uncertain[0] == 2  # the largest spread among the good ones
    for p in plan.proposals:
        if p.reason == "alternative":
            assert cands.mean[p.candidate] >= cands.mean.max() - 1.0  # near-optimal
    assert 3 not in [p.candidate for p in plan.proposals]  # the poor one is never shown


def test_optimism_prefers_a_resolvable_proposal_over_an_exploited_mean() -> None:
    """With κ_up = 0 the tuner exploits the best mean; with κ_up = 2 it proposes the good
    response the ensemble disagrees on (the next round can resolve it)."""
    ledger = _ledger_with_champion(0, [2.0, 2.0, 0.0], 6.0)
    cands = _cands(0, F0)
    exploit = propose_round([cands], ledger, MODEL, 1, ProposalConfig(kappa_up=0.0))
    explore = propose_round([cands], ledger, MODEL, 1, ProposalConfig(kappa_up=2.0))
    assert exploit.proposals[0].candidate == 0  # mean 9.5
    assert explore.proposals[0].candidate == 2  # mean 9.1, spread 0.9


def test_without_a_champion_every_item_is_a_grade() -> None:
    plan = propose_round([_cands(0, F0)], Ledger(), MODEL, 4)
    assert [p.kind for p in plan.proposals] == ["grade"] * 4
    assert all(p.against is None for p in plan.proposals)


def test_budget_split_keeps_the_minimum_and_follows_need() -> None:
    alloc = split_budget({0: 0.0, 1: 1.0, 2: 3.0}, 10, 1)
    assert sum(alloc.values()) == 10
    assert min(alloc.values()) >= 1
    assert alloc[2] > alloc[1] > alloc[0]
    assert alloc == {0: 1, 1: 3, 2: 6}  # 7 left: 7·1/4 = 1.75 → 2, 7·3/4 = 5.25 → 5
    scarce = split_budget({0: 0.1, 1: 5.0, 2: 0.2}, 2, 1)
    assert scarce == {0: 0, 1: 2, 2: 0}  # fewer items than regions: by need alone
    assert split_budget({0: 0.0, 1: 0.0}, 5, 0) in ({0: 3, 1: 2}, {0: 2, 1: 3})
    with pytest.raises(InvalidInputError):
        split_budget({0: 1.0}, -1, 1)


def test_regions_far_from_converged_or_disliked_get_more() -> None:
    """Region 0's champion is as good as its candidates (converged); region 1's is far
    below them; region 2's champion is as good but the calibrator graded its last response
    far below the model's prediction."""
    ledger = Ledger()
    for region, feats, grade in (
        (0, [0.0, 0.4, 0.0], 9.6),
        (1, [3.0, 3.0, 0.0], 4.0),
        (2, [0.0, 0.4, 0.0], 5.0),
    ):
        key = ledger.add_response(region, _weights(0), np.array(feats), round=0, source="cold")
        ledger.add_grade(key, grade, rater="cal", round=0)
    same = np.array([[0.0, 0.4, 0.0], [0.1, 0.4, 0.0]])
    cands = [_cands(0, same), _cands(1, same), _cands(2, same)]
    config = ProposalConfig()
    needs = [region_need(c, ledger, MODEL, config) for c in cands]
    assert needs[0] == pytest.approx(0.5 * 0.04, abs=1e-9)  # only (10 − 9.6)/10 dislike
    assert needs[1] > needs[2] > needs[0]
    plan = propose_round(cands, ledger, MODEL, 9, config)
    assert plan.allocation[1] > plan.allocation[2] > plan.allocation[0] >= 1
    assert sum(plan.allocation.values()) == len(plan) == 9


def test_stopping_rule() -> None:
    rule = StoppingRule(budget=100, min_gain=0.05, patience=2, agreement_std=0.2)
    rising = [RoundSummary(r, 20, (5.0 + r, 6.0 + r), (0.5, 0.5), 0.6) for r in range(3)]
    assert stop_reason(rule, rising) is None
    assert stop_reason(rule, [*rising, RoundSummary(3, 40, (8.0, 9.0), (0.5, 0.5))]) == "budget"
    flat = [RoundSummary(r, 10, (7.0 + 0.01 * r, 7.0), (0.5, 0.5), 0.6) for r in range(3)]
    assert stop_reason(rule, flat) == "converged"
    sure = [RoundSummary(0, 10, (5.0,), (0.5,)), RoundSummary(1, 10, (7.0,), (0.1,), 0.95)]
    assert stop_reason(rule, sure) == "agreement"
    unsure = [RoundSummary(0, 10, (5.0,), (0.5,)), RoundSummary(1, 10, (7.0,), (0.1,), 0.7)]
    assert stop_reason(rule, unsure) is None
    with pytest.raises(InvalidInputError):
        StoppingRule(budget=0)


def test_delivery_is_pessimistic_and_reports_how_sure_it_is() -> None:
    ledger = _ledger_with_champion(0, [0.6, 0.2, 0.0], 9.0)  # shown: mean 9.2, spread 0
    cands = _cands(0, F0)
    exact = EvidenceConfig(model_error=0.0)  # the model's spread alone
    d = deliver(cands, ledger, MODEL, kappa_down=1.0, evidence=exact)
    # μ − σ: row 0 9.1, row 1 9.25, shown 9.2 → row 1, against the best other mean 9.5.
    assert d.source == "local" and d.weights == _weights(1)
    assert d.mean == pytest.approx(9.3) and d.std == pytest.approx(0.05)
    expected = 0.5 * math.erfc(-((9.3 - 9.5) / math.hypot(0.05, 0.4)) / math.sqrt(2))
    assert d.confidence == pytest.approx(expected)
    assert d.confidence < 0.5  # the optimum by mean is not this one
    bold = deliver(cands, ledger, MODEL, kappa_down=0.0, evidence=exact)
    assert bold.weights == _weights(0)


def test_stage_plan_shows_each_candidate_once_and_the_ledger_survives_json() -> None:
    ledger = _ledger_with_champion(0, [2.0, 2.0, 0.0], 6.0)
    cands = _cands(0, F0)
    plan = propose_round([cands], ledger, MODEL, 6)
    staged = stage_plan(plan, [cands], ledger, round=1)
    keys = [k for _, k in staged]
    assert keys[0] == keys[1]  # compared and graded: one response
    assert len(ledger.responses) == 1 + len(set(keys))
    for p, key in staged:
        if p.kind == "grade":
            ledger.add_grade(key, 7.0, rater="cal", round=1)
        else:
            ledger.add_comparison(key, p.against, "a", rater="cal", round=1)
    restored = Ledger.from_dict(json.loads(json.dumps(ledger.to_dict())))
    assert restored.n_answers == ledger.n_answers == 7
    assert restored.to_dict() == ledger.to_dict()
    labels, comparisons = restored.labels(), restored.comparisons()
    assert labels is not None and comparisons is not None
    assert len(labels) == len(restored.grades) and len(comparisons) == 3
    np.testing.assert_array_equal(comparisons.trajectory_ids, sorted(restored.responses))
    assert champion(restored, 0, MODEL, 1.0) != 0  # a shown proposal now beats the cold one
    assert pair_accuracy(MODEL, restored, 1) == 1.0  # every proposal beat the champion 6.0


def test_ledger_refuses_bad_answers() -> None:
    ledger = _ledger_with_champion(0, [1.0, 1.0, 0.0], 5.0)
    with pytest.raises(InvalidInputError):
        ledger.add_grade(5, 3.0, rater="cal", round=0)
    with pytest.raises(InvalidInputError):
        ledger.add_grade(0, 11.0, rater="cal", round=0)
    with pytest.raises(InvalidInputError):
        ledger.add_comparison(0, 0, "a", rater="cal", round=0)
    with pytest.raises(InvalidInputError):
        ledger.add_response(0, _weights(0), np.array([np.nan, 0, 0]), round=0, source="x")
