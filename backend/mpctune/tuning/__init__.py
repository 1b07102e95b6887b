"""Tuning P, Q, R per region by gradient-free search on a learned (or given) cost.

Public API: projections (:func:`project_psd`, :func:`project_pd`), random directions
(:func:`haar_orthogonal`, :func:`random_symmetric_direction`), the optimisers
(:func:`nesterov_spokoiny`, :func:`cma_es`, :func:`random_search`) with their presets.
"""

from mpctune.tuning.baselines import cma_es, random_search
from mpctune.tuning.cones import project_pd, project_psd, project_spectrum, symmetrise
from mpctune.tuning.directions import (
    goe_spectrum,
    haar_orthogonal,
    random_block_direction,
    random_symmetric_direction,
)
from mpctune.tuning.nesterov import BatchCost, SearchTrace, nesterov_spokoiny
from mpctune.tuning.presets import CMAES, DEFAULT, PAPER, PRESETS, RANDOM, Preset, get_preset
from mpctune.tuning.space import Block, MatrixSpace, Point

__all__ = [
    "CMAES",
    "DEFAULT",
    "PAPER",
    "PRESETS",
    "RANDOM",
    "BatchCost",
    "Block",
    "MatrixSpace",
    "Point",
    "Preset",
    "SearchTrace",
    "cma_es",
    "get_preset",
    "goe_spectrum",
    "haar_orthogonal",
    "nesterov_spokoiny",
    "project_pd",
    "project_psd",
    "project_spectrum",
    "random_block_direction",
    "random_search",
    "random_symmetric_direction",
    "symmetrise",
]
