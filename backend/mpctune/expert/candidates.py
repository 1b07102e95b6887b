"""Closed-loop candidates to grade: step responses of random tunings over regions.

Random tunings drawn all from one eigenvalue range cluster around "medium"; calibrators must
also see sluggish and aggressive loops.  Candidate ``i`` gets an aggressiveness
``a_i ∈ [0, 1]`` by stratified sampling (one draw per stratum ``[(j)/n, (j+1)/n)``, strata
shuffled), and R's eigenvalues are drawn log-uniformly in one decade either side of
``10^(1.5 − 3·a_i)`` (floored at λ_min(R) = 0.01): from R ≈ 30 (sluggish) to R ≈ 0.03
(aggressive), against P, Q eigenvalues in [0.1, 10].  Regions are assigned round-robin
from a random permutation, so every region gets candidates over the whole spread.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError

if TYPE_CHECKING:  # mpc and sim (numba kernels, plant data) are imported only when used
    from mpctune.mpc import Weights
    from mpctune.sim import StepResponse
    from mpctune.sim.scenario import RegionRef

FloatArray = NDArray[np.float64]

#: log10 of R's central eigenvalue for the most sluggish (a = 0) and most aggressive (a = 1).
R_CENTRE_SLUGGISH = 1.5
R_CENTRE_AGGRESSIVE = -1.5


def aggressiveness_levels(n: int, rng: np.random.Generator) -> FloatArray:
    """Stratified levels in [0, 1): one uniform draw in each of ``n`` strata, shuffled."""
    return np.asarray((rng.permutation(n) + rng.random(n)) / max(n, 1))


def weights_for_level(level: float, rng: np.random.Generator) -> Weights:
    """Random weights with R's eigenvalues centred by aggressiveness ``level`` ∈ [0, 1]."""
    from mpctune.mpc.weights import R_EIGENVALUE_FLOOR, WeightRanges, random_weights

    centre = R_CENTRE_SLUGGISH + (R_CENTRE_AGGRESSIVE - R_CENTRE_SLUGGISH) * level
    low = max(R_EIGENVALUE_FLOOR, 10.0 ** (centre - 1.0))
    high = max(low, 10.0 ** (centre + 1.0))
    return random_weights(rng, ranges=WeightRanges(r=(low, high)))


def candidate_tunings(
    regions: Sequence[RegionRef], n: int, rng: np.random.Generator
) -> tuple[list[RegionRef], list[Weights], FloatArray]:
    """The (region, weights) pairs of :func:`closed_loop_candidates` and their levels."""
    if n < 0:
        raise InvalidInputError(f"n must be ≥ 0, got {n}")
    if not regions:
        raise InvalidInputError("at least one region is needed")
    levels = aggressiveness_levels(n, rng)
    order = rng.permutation(len(regions))
    chosen = [regions[int(order[i % len(regions)])] for i in range(n)]
    weights = [weights_for_level(float(a), rng) for a in levels]
    return chosen, weights, levels


def closed_loop_candidates(
    regions: Sequence[RegionRef],
    n: int,
    rng: np.random.Generator,
    *,
    plant: str = "airpath4",
    n_jobs: int = 1,
) -> list[StepResponse]:
    """Step responses of ``n`` random tunings spread over regions and aggressiveness.

    Parameters
    ----------
    regions : sequence of Region
        Regions to spread the candidates over (e.g. ``default_regions().regions``).
    n : int
        Number of candidates.
    rng : numpy.random.Generator
        Draws levels, region assignment and weights (reproducible).
    plant : {"airpath4", "wahlstrom"}
        Plant of the closed loop.
    n_jobs : int
        Worker processes for the simulations (see ``mpctune.sim.step_responses``).

    Returns
    -------
    list of StepResponse
        Each with its ``weights`` and ``region_index`` kept.
    """
    from mpctune.sim import step_responses

    chosen, weights, _ = candidate_tunings(regions, n, rng)
    if n == 0:
        return []
    return step_responses(chosen, weights, plant=plant, n_jobs=n_jobs)
