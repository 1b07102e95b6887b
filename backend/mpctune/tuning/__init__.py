"""Tuning P, Q, R per region by gradient-free search on a learned (or given) cost.

Public API: projections (:func:`project_psd`, :func:`project_pd`), random directions
(:func:`haar_orthogonal`, :func:`random_symmetric_direction`), the optimisers
(:func:`nesterov_spokoiny`, :func:`cma_es`, :func:`random_search`) with their presets,
objectives (:class:`LearnedCost`, :class:`FeatureCost`), the region drivers
(:func:`tune_region`, :func:`tune_regions`, and the fan-out steps :func:`plan_region`,
:func:`run_restart`, :func:`assemble_region`) and the polish on the engine stand-in
(:func:`polish_region`, :func:`cycle_guard`, :func:`repair_entries`, :func:`cycle_fallback`).
"""

from mpctune.mpc.weights import haar_orthogonal
from mpctune.tuning.baselines import cma_es, random_search
from mpctune.tuning.cones import project_pd, project_psd, project_spectrum, symmetrise
from mpctune.tuning.directions import (
    goe_spectrum,
    random_block_direction,
    random_symmetric_direction,
)
from mpctune.tuning.entry import EntryRepair, repair_entries
from mpctune.tuning.nesterov import BatchCost, SearchTrace, nesterov_spokoiny
from mpctune.tuning.objectives import (
    FeatureCost,
    LearnedCost,
    ObjectiveProvenance,
    RegionObjective,
    ResponseObjective,
)
from mpctune.tuning.parallel import TuningRun, tune_regions
from mpctune.tuning.polish import (
    Candidate,
    CycleCheck,
    FallbackCheck,
    Polish,
    PolishedSet,
    PolishRound,
    cycle_fallback,
    cycle_guard,
    fall_back,
    guard_round,
    polish_region,
    polish_set,
    target_plant,
    toward_default,
)
from mpctune.tuning.presets import CMAES, DEFAULT, PAPER, PRESETS, RANDOM, Preset, get_preset
from mpctune.tuning.region import (
    ProgressCallback,
    RegionPlan,
    RegionTuning,
    RestartResult,
    Start,
    assemble_region,
    plan_region,
    run_restart,
    tune_region,
)
from mpctune.tuning.space import Block, MatrixSpace, Point

__all__ = [
    "CMAES",
    "DEFAULT",
    "PAPER",
    "PRESETS",
    "RANDOM",
    "BatchCost",
    "Block",
    "Candidate",
    "CycleCheck",
    "EntryRepair",
    "FallbackCheck",
    "FeatureCost",
    "LearnedCost",
    "MatrixSpace",
    "ObjectiveProvenance",
    "Point",
    "Polish",
    "PolishRound",
    "PolishedSet",
    "Preset",
    "ProgressCallback",
    "RegionObjective",
    "RegionPlan",
    "RegionTuning",
    "ResponseObjective",
    "RestartResult",
    "SearchTrace",
    "Start",
    "TuningRun",
    "assemble_region",
    "cma_es",
    "cycle_fallback",
    "cycle_guard",
    "fall_back",
    "get_preset",
    "goe_spectrum",
    "guard_round",
    "haar_orthogonal",
    "nesterov_spokoiny",
    "plan_region",
    "polish_region",
    "polish_set",
    "project_pd",
    "project_psd",
    "project_spectrum",
    "random_block_direction",
    "random_search",
    "random_symmetric_direction",
    "repair_entries",
    "run_restart",
    "symmetrise",
    "target_plant",
    "toward_default",
    "tune_region",
    "tune_regions",
]
