"""Expert feedback rounds ("campaigns"): the calibrators grade what the tuner proposes.

Numerical core only (no web, database or job code).  A round: the cost model is trained on
everything graded so far (:mod:`mpctune.costmodel.raters` for rater effects), each region is
tuned on it, the candidates of each region — tuned result, search path, local alternatives —
are scored by the ensemble (:mod:`~mpctune.campaign.candidates`), and :func:`propose_round`
chooses the items the calibrators see next (grades and comparisons against each region's
champion), spending the budget where it pays.  :func:`deliver` gives each region's result (a
pessimistic pick, shown responses scored with the answers about them,
:mod:`~mpctune.campaign.evidence`) and how sure it is; :func:`stop_reason` ends the campaign.
"""

from mpctune.campaign.candidates import (
    RegionCandidates,
    path_weights,
    region_candidates,
    safe_candidates,
)
from mpctune.campaign.delivery import (
    Delivery,
    RoundSummary,
    StoppingRule,
    deliver,
    pair_accuracy,
    stop_reason,
)
from mpctune.campaign.evidence import EvidenceConfig, region_posterior, shown_posterior
from mpctune.campaign.ledger import ComparisonAnswer, GradeAnswer, Ledger, ShownResponse
from mpctune.campaign.proposals import (
    ITEM_ORDER,
    Proposal,
    ProposalConfig,
    RoundPlan,
    champion,
    propose_round,
    region_need,
    region_picks,
    split_budget,
    stage_plan,
)

__all__ = [
    "ITEM_ORDER",
    "ComparisonAnswer",
    "Delivery",
    "EvidenceConfig",
    "GradeAnswer",
    "Ledger",
    "Proposal",
    "ProposalConfig",
    "RegionCandidates",
    "RoundPlan",
    "RoundSummary",
    "ShownResponse",
    "StoppingRule",
    "champion",
    "deliver",
    "pair_accuracy",
    "path_weights",
    "propose_round",
    "region_candidates",
    "region_need",
    "region_picks",
    "region_posterior",
    "safe_candidates",
    "shown_posterior",
    "split_budget",
    "stage_plan",
    "stop_reason",
]
