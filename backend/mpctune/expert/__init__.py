"""Modelled and simulated experts (the paper's Sec. III-C-1 data side).

- :class:`SimulatedCalibrator` and the presets :data:`CALIBRATORS` — documented hidden costs
  over the features, with noise and bias: ``true_badness``, ``grade``, ``prefer``.
- :func:`synthesize_response` — responses built to have chosen features.
- :func:`synthesize_labels` — the paper's label synthesis for clearly unacceptable features.
- :func:`select_queries`, :func:`cold_start`, :func:`mix_probes`, :func:`next_queries` —
  active learning with repeated probes.
- :func:`closed_loop_candidates` — closed-loop responses of random tunings to grade.
"""

from mpctune.expert.calibrators import CALIBRATORS, Penalty, SimulatedCalibrator
from mpctune.expert.candidates import (
    aggressiveness_levels,
    candidate_tunings,
    closed_loop_candidates,
)
from mpctune.expert.labels import (
    LabelSynthesis,
    SynthesisRule,
    SynthesizedLabels,
    fit_rule,
    synthesize_labels,
)
from mpctune.expert.queries import (
    DisagreementModel,
    Query,
    cold_start,
    mix_probes,
    next_queries,
    select_queries,
)
from mpctune.expert.synthesis import (
    SYNTHESIS_RANGES,
    SYNTHESIS_TARGETS,
    SyntheticResponse,
    random_targets,
    synthesize_response,
    synthetic_candidates,
)

__all__ = [
    "CALIBRATORS",
    "SYNTHESIS_RANGES",
    "SYNTHESIS_TARGETS",
    "DisagreementModel",
    "LabelSynthesis",
    "Penalty",
    "Query",
    "SimulatedCalibrator",
    "SynthesisRule",
    "SynthesizedLabels",
    "SyntheticResponse",
    "aggressiveness_levels",
    "candidate_tunings",
    "closed_loop_candidates",
    "cold_start",
    "fit_rule",
    "mix_probes",
    "next_queries",
    "random_targets",
    "select_queries",
    "synthesize_labels",
    "synthesize_response",
    "synthetic_candidates",
]
