"""The delivered result per region (a pessimistic pick) and how sure it is; when to stop.

The result a campaign delivers is the response with the best *pessimistic* score
``μ − κ·σ`` among the region's candidates and the responses already shown there: where
the ensemble disagrees, a response with evidence wins over an uncertain optimum.  A shown
response's ``μ, σ`` combine the model with the calibrators' grades and comparisons of it
(:mod:`~mpctune.campaign.evidence`); a candidate nobody has seen has the model's mean and
its spread widened by the model's error beyond the ensemble's.  Its
*confidence* is the probability, under independent Gaussian predictions, that it is better
than the best other option, ``Φ((μ_d − μ_alt) / sqrt(σ_d² + σ_alt²))``.

The stopping rule ends a campaign at the first of: the grade budget is spent; the delivered
results' mean predicted grade improved by less than ``min_gain`` for ``patience`` rounds in
a row (no more improvement); the model agrees with itself and with the calibrators — every
delivered result's spread below ``agreement_std`` and the model's accuracy on the last
round's comparisons (before it was trained on them) at least ``agreement_accuracy``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

from mpctune.campaign.candidates import RegionCandidates
from mpctune.campaign.evidence import EvidenceConfig, shown_posterior
from mpctune.campaign.ledger import Ledger
from mpctune.costmodel import CostModel
from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights


@dataclass(frozen=True)
class Delivery:
    """The delivered tuning of one region and how sure the model is of it.

    Attributes
    ----------
    region_index : int
    weights : Weights
    source : str
        ``"shown"`` (a response the calibrators saw) or the candidate's source.
    mean, std : float
        Predicted grade and its spread [grade points] (module docstring).
    confidence : float
        Probability it beats the best other option (module docstring); 1 without one.
    """

    region_index: int
    weights: Weights
    source: str
    mean: float
    std: float
    confidence: float

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "region": self.region_index,
            **self.weights.to_dict(),
            "source": self.source,
            "mean": self.mean,
            "std": self.std,
            "confidence": self.confidence,
        }


def deliver(
    candidates: RegionCandidates,
    ledger: Ledger,
    model: CostModel,
    *,
    kappa_down: float = 1.0,
    evidence: EvidenceConfig | None = None,
) -> Delivery:
    """The pessimistic pick among a region's candidates and its shown responses.

    A shown response is scored by what the calibrators said about it combined with the
    model (:func:`~mpctune.campaign.evidence.region_posterior`); a candidate nobody has seen
    by the model alone, its spread widened by the model's error ``τ``.
    """
    evidence = evidence or EvidenceConfig()
    keys, shown_mean, shown_std = shown_posterior(candidates.region_index, ledger, model, evidence)
    weights = list(candidates.weights) + [ledger.responses[k].weights for k in keys]
    sources = list(candidates.sources) + ["shown"] * len(keys)
    mean = np.concatenate([candidates.mean, shown_mean])
    std = np.concatenate([np.hypot(candidates.std, evidence.model_error), shown_std])
    i = int(np.argmax(mean - kappa_down * std))
    others = np.delete(np.arange(mean.size), i)
    confidence = 1.0
    if others.size:
        j = int(others[np.argmax(mean[others])])
        spread = math.hypot(float(std[i]), float(std[j]))
        gap = float(mean[i] - mean[j])
        confidence = float(stats.norm.cdf(gap / spread)) if spread > 0 else float(gap >= 0)
    return Delivery(
        candidates.region_index, weights[i], sources[i], float(mean[i]), float(std[i]), confidence
    )


@dataclass(frozen=True)
class RoundSummary:
    """What one finished round leaves for the stopping rule.

    Attributes
    ----------
    round : int
    answers : int
        Grades plus comparisons given in the round.
    delivered_mean, delivered_std : tuple of float
        Per region, the delivered result's predicted grade and spread after the round.
    pair_accuracy : float
        The pre-round model's accuracy on the round's comparisons (NaN without any).
    """

    round: int
    answers: int
    delivered_mean: tuple[float, ...]
    delivered_std: tuple[float, ...]
    pair_accuracy: float = math.nan


@dataclass(frozen=True)
class StoppingRule:
    """Settings of :func:`stop_reason` (module docstring)."""

    budget: int
    min_gain: float = 0.05
    patience: int = 2
    agreement_std: float = 0.15
    agreement_accuracy: float = 0.9

    def __post_init__(self) -> None:
        if self.budget < 1 or self.patience < 1:
            raise InvalidInputError("budget and patience must be ≥ 1")


def stop_reason(rule: StoppingRule, history: Sequence[RoundSummary]) -> str | None:
    """``"budget"``, ``"converged"``, ``"agreement"`` or None (go on)."""
    if sum(h.answers for h in history) >= rule.budget:
        return "budget"
    if len(history) > rule.patience:
        means = [float(np.mean(h.delivered_mean)) for h in history]
        gains = np.diff(means)[-rule.patience :]
        if np.all(gains < rule.min_gain):
            return "converged"
    if history:
        last = history[-1]
        calm = bool(np.max(last.delivered_std) < rule.agreement_std)
        if calm and last.pair_accuracy >= rule.agreement_accuracy:
            return "agreement"
    return None


def pair_accuracy(model: CostModel, ledger: Ledger, round: int) -> float:
    """Share of a round's decided comparisons the model orders as the calibrator did."""
    given = [c for c in ledger.comparisons_given if c.round == round and c.outcome != "tie"]
    if not given:
        return math.nan
    Fa = np.vstack([ledger.responses[c.key_a].features for c in given])
    Fb = np.vstack([ledger.responses[c.key_b].features for c in given])
    a_better = model.predict_grade(Fa) > model.predict_grade(Fb)
    return float(np.mean(a_better == np.array([c.outcome == "a" for c in given])))
