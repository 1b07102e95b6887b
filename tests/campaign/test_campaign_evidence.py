"""The answers about shown responses, combined with the model (campaign.evidence)."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.campaign import (
    EvidenceConfig,
    Ledger,
    RegionCandidates,
    champion,
    deliver,
    region_posterior,
)
from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights


class LinearModel:
    """Grade = f0; ensemble spread = f1; optional rater effects in its provenance."""

    def __init__(self, effects: dict[str, dict[str, float]] | None = None) -> None:
        self.provenance: dict[str, object] = (
            {} if effects is None else {"rater_effects": {"raters": effects}}
        )

    def predict_with_uncertainty(self, F):
        F = np.atleast_2d(np.asarray(F, dtype=float))
        return F[:, 0].copy(), F[:, 1].copy()

    def predict_grade(self, F):
        return self.predict_with_uncertainty(F)[0]


def _w(k: int) -> Weights:
    return Weights(np.eye(4) * (1 + k), np.eye(4), np.eye(3))


def _shown(ledger: Ledger, mean: float, spread: float, k: int) -> int:
    return ledger.add_response(0, _w(k), np.array([mean, spread]), round=1, source="tuned")


def test_grades_combine_with_the_prior_as_gaussians() -> None:
    ledger = Ledger()
    key = _shown(ledger, 8.5, 0.3, 0)
    for g in (7.9, 8.1):
        ledger.add_grade(key, g, rater="cal", round=1)
    config = EvidenceConfig(model_error=0.4, grade_noise=0.5)
    mean, std = region_posterior([key], ledger, LinearModel(), config)
    prior = 0.3**2 + 0.4**2  # ensemble spread and the model's error
    precision = 1 / prior + 2 / 0.5**2
    assert mean[0] == pytest.approx((8.5 / prior + (7.9 + 8.1) / 0.5**2) / precision)
    assert std[0] == pytest.approx(precision**-0.5)


def test_rater_effects_map_a_grade_to_the_consensus_scale() -> None:
    """A rater who grades ``−1 + 1.25·x`` gave 9: that is 8 on the model's scale, and with
    next to no weight on the prior the posterior is 8 ± noise/scale."""
    ledger = Ledger()
    key = _shown(ledger, 5.0, 100.0, 0)
    ledger.add_grade(key, 9.0, rater="lenient", round=1)
    model = LinearModel({"lenient": {"bias": -1.0, "scale": 1.25, "noise": 0.5}})
    mean, std = region_posterior([key], ledger, model)
    assert mean[0] == pytest.approx((9.0 + 1.0) / 1.25, abs=1e-3)
    assert std[0] == pytest.approx(0.5 / 1.25, abs=1e-3)


def test_a_comparison_overrules_a_confident_model() -> None:
    """The model is sure ``a`` is better (8.5 ± 0.06 against 8.3 ± 0.5); the calibrator
    preferred ``b`` twice, so ``b`` ends above ``a``.  A tie pulls two responses together."""
    ledger = Ledger()
    a = _shown(ledger, 8.5, 0.06, 0)
    b = _shown(ledger, 8.3, 0.5, 1)
    model = LinearModel()
    before, _ = region_posterior([a, b], ledger, model)
    assert before[0] > before[1]
    for _ in range(2):
        ledger.add_comparison(b, a, "a", rater="cal", round=2)
    mean, std = region_posterior([a, b], ledger, model)
    assert mean[1] > mean[0]
    assert np.all(std < 0.5)
    assert champion(ledger, 0, model, kappa_down=0.0) == b

    tied = Ledger()
    c = _shown(tied, 9.0, 0.2, 0)
    d = _shown(tied, 7.0, 0.2, 1)
    tied.add_comparison(c, d, "tie", rater="cal", round=2)
    mean, _ = region_posterior([c, d], tied, model)
    assert 7.0 < mean[1] < mean[0] < 9.0
    assert mean[0] - mean[1] < 1.0
    assert np.mean(mean) == pytest.approx(8.0)


def test_answers_about_other_responses_are_left_out() -> None:
    ledger = Ledger()
    a = _shown(ledger, 8.0, 0.2, 0)
    b = _shown(ledger, 6.0, 0.2, 1)
    ledger.add_comparison(b, a, "a", rater="cal", round=2)
    ledger.add_grade(b, 9.9, rater="cal", round=2)
    mean, std = region_posterior([a], ledger, LinearModel(), EvidenceConfig(model_error=0.3))
    assert mean[0] == pytest.approx(8.0)
    assert std[0] == pytest.approx(np.hypot(0.2, 0.3))


def test_delivery_prefers_a_graded_response_over_an_unseen_optimum() -> None:
    """The tuned candidate is predicted 8.5 ± 0.1 and nobody has seen it; the shown response
    was predicted 8.3 and graded 8.4 twice.  The model's error beyond its spread makes the
    shown response the safer pick; with that error taken as zero the unseen one wins."""
    ledger = Ledger()
    key = _shown(ledger, 8.3, 0.1, 5)
    for _ in range(2):
        ledger.add_grade(key, 8.4, rater="cal", round=1)
    F = np.array([[8.5, 0.1], [6.0, 0.1]])
    model = LinearModel()
    mean, std = model.predict_with_uncertainty(F)
    cands = RegionCandidates(0, (_w(0), _w(1)), F, ("tuned", "local"), mean, std)
    d = deliver(cands, ledger, model)
    assert d.source == "shown" and d.weights == _w(5)
    assert 8.3 < d.mean < 8.4
    bold = deliver(cands, ledger, model, evidence=EvidenceConfig(model_error=0.0))
    assert bold.source == "tuned"


def test_noise_levels_must_be_positive() -> None:
    with pytest.raises(InvalidInputError):
        EvidenceConfig(comparison_noise=0.0)
    with pytest.raises(InvalidInputError):
        EvidenceConfig(model_error=-0.1)
