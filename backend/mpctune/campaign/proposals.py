"""What a round puts in front of the calibrators, and how the budget is split over regions.

Per region the round chooses among the candidates (:class:`~mpctune.campaign.candidates.
RegionCandidates`) with the ensemble's mean ``μ`` and spread ``σ`` of the predicted grade:

- the **optimistic pick** ``argmax μ + κ_up·σ`` (upper confidence bound): where the ensemble
  disagrees, a response the next round can resolve is preferred over an uncertain optimum;
- **near-optimal alternatives**: candidates within ``near`` grade points of the best mean,
  taken far from the responses already chosen in feature space;
- the **most uncertain among the good**: largest ``σ`` among the near-optimal candidates.

Items are grades or comparisons against the region's *champion* — the shown response with
the best pessimistic score ``μ − κ_down·σ``, the model's view combined with the answers
about it (:mod:`~mpctune.campaign.evidence`; people compare more reliably than they rate).  A
region's items follow :data:`ITEM_ORDER`; without a champion every item is a grade.

The budget goes where it pays: every region gets ``min_per_region`` items, the rest in
proportion to each region's *need* — the optimistic gain of its best candidate over its
champion (far from converged) plus how much the calibrator disliked its last shown response
(low grade, or graded below the model's prediction).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mpctune.campaign.candidates import RegionCandidates
from mpctune.campaign.evidence import EvidenceConfig, shown_posterior
from mpctune.campaign.ledger import Ledger
from mpctune.conventions import GRADE_MAX
from mpctune.costmodel import CostModel
from mpctune.errors import InvalidInputError

FloatArray = NDArray[np.float64]
Reason = Literal["optimistic", "alternative", "uncertain"]
#: Order of a region's items: (kind, reason); the k-th item of a region is entry k mod len.
ITEM_ORDER: tuple[tuple[str, Reason], ...] = (
    ("compare", "optimistic"),
    ("grade", "optimistic"),
    ("compare", "uncertain"),
    ("compare", "alternative"),
    ("grade", "uncertain"),
    ("grade", "alternative"),
)


@dataclass(frozen=True)
class ProposalConfig:
    """Settings of :func:`propose_round` (module docstring).

    Attributes
    ----------
    kappa_up, kappa_down : float
        Spread multipliers of the optimistic and pessimistic scores.
    near : float
        Grade points below the best mean that still count as near-optimal.
    min_per_region : int
        Items every region gets (≥ 0).
    dislike_weight : float
        Weight of "the calibrator disliked the last shown response" in a region's need.
    evidence : EvidenceConfig
        Noise levels with which the answers score the shown responses (champions).
    """

    kappa_up: float = 1.0
    kappa_down: float = 1.0
    near: float = 1.0
    min_per_region: int = 1
    dislike_weight: float = 0.5
    evidence: EvidenceConfig = field(default_factory=EvidenceConfig)

    def __post_init__(self) -> None:
        if min(self.kappa_up, self.kappa_down, self.near, self.dislike_weight) < 0:
            raise InvalidInputError("proposal settings must be ≥ 0")
        if self.min_per_region < 0:
            raise InvalidInputError("min_per_region must be ≥ 0")


@dataclass(frozen=True)
class Proposal:
    """One item for a calibrator.

    ``candidate`` indexes the region's :class:`RegionCandidates`; ``against`` is the ledger
    key of the champion it is compared with (None for a grade).
    """

    kind: Literal["grade", "compare"]
    region_index: int
    candidate: int
    reason: Reason
    against: int | None = None


@dataclass(frozen=True)
class RoundPlan:
    """A round's items with the budget split that produced them."""

    proposals: tuple[Proposal, ...]
    allocation: dict[int, int]
    needs: dict[int, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.proposals)


def champion(
    ledger: Ledger,
    region_index: int,
    model: CostModel,
    kappa_down: float,
    evidence: EvidenceConfig | None = None,
) -> int | None:
    """Ledger key of the region's shown response with the best ``μ − κ·σ`` (None if none),
    scored with the calibrators' answers (:func:`~mpctune.campaign.evidence.shown_posterior`)."""
    best = _scored_champion(ledger, region_index, model, kappa_down, evidence)
    return None if best is None else best[0]


def _scored_champion(
    ledger: Ledger,
    region_index: int,
    model: CostModel,
    kappa_down: float,
    evidence: EvidenceConfig | None,
) -> tuple[int, float] | None:
    """The champion's ledger key and its posterior mean grade (None if nothing is shown)."""
    keys, mean, std = shown_posterior(region_index, ledger, model, evidence)
    if not keys:
        return None
    i = int(np.argmax(mean - kappa_down * std))
    return keys[i], float(mean[i])


def region_need(
    cands: RegionCandidates, ledger: Ledger, model: CostModel, config: ProposalConfig
) -> float:
    """How much one more item in this region is expected to pay [grade points]."""
    best_up = float(np.max(cands.mean + config.kappa_up * cands.std))
    best = _scored_champion(ledger, cands.region_index, model, config.kappa_down, config.evidence)
    if best is None:
        return best_up  # nothing shown yet: everything to gain
    gain = max(0.0, best_up - best[1])
    last = [g for g in ledger.grades if ledger.responses[g.key].region_index == cands.region_index]
    dislike = 0.0
    if last:
        g = last[-1]
        predicted = float(model.predict_grade(ledger.responses[g.key].features[None, :])[0])
        dislike = (GRADE_MAX - g.grade) / GRADE_MAX + max(0.0, predicted - g.grade) / 2.0
    return gain + config.dislike_weight * dislike


def split_budget(needs: dict[int, float], budget: int, min_per_region: int) -> dict[int, int]:
    """Items per region: ``min_per_region`` each (as far as the budget goes), the rest in
    proportion to ``needs`` (largest remainders; ties to the lower region index)."""
    if budget < 0:
        raise InvalidInputError(f"budget must be ≥ 0, got {budget}")
    regions = sorted(needs)
    alloc = {r: 0 for r in regions}
    if not regions or budget == 0:
        return alloc
    floor = min(min_per_region, budget // len(regions))
    for r in regions:
        alloc[r] = floor
    left = budget - floor * len(regions)
    # Regions by need, so a budget below one item each goes to the neediest.
    need = np.array([max(needs[r], 0.0) for r in regions])
    if need.sum() <= 0:
        need = np.ones(len(regions))
    share = left * need / need.sum()
    whole = np.floor(share).astype(int)
    order = sorted(range(len(regions)), key=lambda i: (-(share[i] - whole[i]), -need[i], i))
    for i in order[: left - int(whole.sum())]:
        whole[i] += 1
    for i, r in enumerate(regions):
        alloc[r] += int(whole[i])
    return alloc


def _robust_scale(F: FloatArray) -> FloatArray:
    spread = np.percentile(F, 90, axis=0) - np.percentile(F, 10, axis=0)
    return np.asarray(F / np.where(spread > 1e-9, spread, 1.0))


def _far_pick(
    scores: FloatArray, eligible: NDArray[np.bool_], X: FloatArray, chosen: list[int]
) -> int | None:
    """Best ``scores`` among eligible rows, discounted near already chosen rows."""
    idx = np.flatnonzero(eligible & ~np.isin(np.arange(scores.size), chosen))
    if idx.size == 0:
        return None
    if not chosen:
        return int(idx[np.argmax(scores[idx])])
    d = np.min(np.linalg.norm(X[idx, None, :] - X[None, chosen, :], axis=2), axis=1)
    spacing = float(np.median(d)) if np.median(d) > 0 else 1.0
    keep = 1.0 - np.exp(-d / spacing)
    value = (scores[idx] - scores[idx].min() + 1e-6) * keep
    return int(idx[np.argmax(value)])


def region_picks(
    cands: RegionCandidates, k: int, config: ProposalConfig
) -> dict[Reason, list[int]]:
    """Candidate indices for each reason (enough for ``k`` items)."""
    X = _robust_scale(cands.features)
    ucb = cands.mean + config.kappa_up * cands.std
    best = int(np.argmax(ucb))
    chosen = [best]
    picks: dict[Reason, list[int]] = {"optimistic": [best], "alternative": [], "uncertain": []}
    near = cands.mean >= cands.mean.max() - config.near
    n_each = max(1, k // 2)
    for _ in range(n_each):
        for reason, scores, eligible in (
            ("uncertain", cands.std, near),
            ("alternative", cands.mean, near),
        ):
            # Never pad with poor candidates: with the near-optimal ones used up, a reason's
            # later items repeat its picks (repeat probes for grades).
            pick = _far_pick(scores, eligible, X, chosen)
            if pick is not None:
                picks[reason].append(pick)  # type: ignore[index]
                chosen.append(pick)
    return picks


def propose_round(
    candidates: Sequence[RegionCandidates],
    ledger: Ledger,
    model: CostModel,
    budget: int,
    config: ProposalConfig | None = None,
) -> RoundPlan:
    """The next round's items: per region optimistic pick, alternatives, uncertain ones.

    Parameters
    ----------
    candidates : sequence of RegionCandidates
        One per region, scored by ``model``.
    ledger : Ledger
        What has been shown and answered (for champions and needs).
    model : CostModel
        The current cost model.
    budget : int
        Items (grades plus comparisons) in this round.
    config : ProposalConfig, optional

    Returns
    -------
    RoundPlan
    """
    config = config or ProposalConfig()
    by_region = {c.region_index: c for c in candidates}
    if len(by_region) != len(candidates):
        raise InvalidInputError("one RegionCandidates per region")
    needs = {r: region_need(c, ledger, model, config) for r, c in by_region.items()}
    alloc = split_budget(needs, budget, config.min_per_region)
    out: list[Proposal] = []
    for r in sorted(by_region):
        k = alloc[r]
        if k == 0:
            continue
        picks = region_picks(by_region[r], k, config)
        champ = champion(ledger, r, model, config.kappa_down, config.evidence)
        used = {"optimistic": 0, "alternative": 0, "uncertain": 0}
        for j in range(k):
            kind, reason = ITEM_ORDER[j % len(ITEM_ORDER)]
            pool = picks[reason] or picks["optimistic"]
            cand = pool[min(used[reason], len(pool) - 1)]
            if kind == "compare" or reason != "optimistic":
                used[reason] += 1
            if kind == "compare" and champ is not None:
                out.append(Proposal("compare", r, cand, reason, against=champ))
            else:
                out.append(Proposal("grade", r, cand, reason))
    return RoundPlan(tuple(out), alloc, needs)


def stage_plan(
    plan: RoundPlan, candidates: Sequence[RegionCandidates], ledger: Ledger, *, round: int
) -> list[tuple[Proposal, int]]:
    """Record the plan's responses in the ledger (each candidate once per round).

    Returns each proposal with the ledger key of the response it shows; a job queues these
    for the Grade and Compare pages, a benchmark answers them with a simulated calibrator.
    """
    by_region = {c.region_index: c for c in candidates}
    keys: dict[tuple[int, int], int] = {}
    out = []
    for p in plan.proposals:
        ident = (p.region_index, p.candidate)
        if ident not in keys:
            cands = by_region[p.region_index]
            keys[ident] = ledger.add_response(
                p.region_index,
                cands.weights[p.candidate],
                cands.features[p.candidate],
                round=round,
                source=f"{cands.sources[p.candidate]}/{p.reason}",
            )
        out.append((p, keys[ident]))
    return out
