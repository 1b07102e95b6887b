"""Baseline optimisers on the same objective and search space: CMA-ES and random search.

Both return a :class:`~mpctune.tuning.nesterov.SearchTrace` like the Nesterov–Spokoiny
method, so a region's tuning can be run with any of them at a matched evaluation budget.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpctune.tuning.nesterov import BatchCost, IterationCallback, SearchTrace, evaluate
from mpctune.tuning.presets import Preset
from mpctune.tuning.space import Point

FloatArray = NDArray[np.float64]
PointSampler = Callable[[np.random.Generator], Point]
"""Draws one random feasible point (e.g. ``random_weights`` as matrices)."""

# CMA-ES needs finite values; a failed candidate ranks below every finite one by this margin.
_FAILURE_MARGIN = 1e3


def cma_es(
    cost: BatchCost,
    start: Point,
    preset: Preset,
    rng: np.random.Generator,
    *,
    start_cost: float,
    on_iteration: IterationCallback | None = None,
) -> SearchTrace:
    """Minimise ``cost`` by CMA-ES (``cma`` package) in the preset's coordinates.

    The search runs on the isometric vectorisation of the coordinates
    (:meth:`~mpctune.tuning.space.MatrixSpace.to_vector`); every candidate is projected into
    the feasible set before evaluation.  Population ``preset.directions``, generations
    ``preset.iterations``, initial step ``preset.sigma0``; random numbers come from ``rng``.

    Parameters
    ----------
    cost : callable
        Batch objective.
    start : tuple of ndarray
        Initial mean (matrices).
    preset : Preset
        Settings (see above).
    rng : numpy.random.Generator
        Source of randomness (cma's global seeding is disabled).
    start_cost : float
        Cost of ``start``.
    on_iteration : callable, optional
        Progress callback ``(generation, best_cost)``.

    Returns
    -------
    SearchTrace
        Best candidate evaluated and the cost history.
    """
    space = preset.space()
    es = _make_strategy(space.to_vector(space.to_params(start)), preset, rng)
    best, best_cost, history, used = start, float(start_cost), [], 0
    for j in range(preset.iterations):
        xs = es.ask()
        points = [space.to_weights(space.from_vector(np.asarray(x))) for x in xs]
        costs = evaluate(cost, points)
        used += len(points)
        i = int(np.argmin(costs))
        if costs[i] < best_cost:
            best, best_cost = points[i], float(costs[i])
        es.tell(xs, _finite_ranks(costs).tolist())
        history.append(best_cost)
        if on_iteration is not None:
            on_iteration(j, best_cost)
    return SearchTrace(best, best_cost, float(start_cost), tuple(history), used)


def random_search(
    cost: BatchCost,
    sampler: PointSampler,
    preset: Preset,
    rng: np.random.Generator,
    *,
    start: Point,
    start_cost: float,
    on_iteration: IterationCallback | None = None,
) -> SearchTrace:
    """Evaluate ``preset.iterations`` batches of ``preset.directions`` random points.

    Parameters
    ----------
    cost : callable
        Batch objective.
    sampler : callable
        Draws one random point from a generator.
    preset : Preset
        Budget (iterations × directions).
    rng : numpy.random.Generator
        Source of randomness.
    start, start_cost
        The incumbent before the search.
    on_iteration : callable, optional
        Progress callback ``(batch, best_cost)``.

    Returns
    -------
    SearchTrace
        Best point seen.
    """
    best, best_cost, history, used = start, float(start_cost), [], 0
    for j in range(preset.iterations):
        points = [sampler(rng) for _ in range(preset.directions)]
        costs = evaluate(cost, points)
        used += len(points)
        i = int(np.argmin(costs))
        if costs[i] < best_cost:
            best, best_cost = points[i], float(costs[i])
        history.append(best_cost)
        if on_iteration is not None:
            on_iteration(j, best_cost)
    return SearchTrace(best, best_cost, float(start_cost), tuple(history), used)


def _make_strategy(x0: FloatArray, preset: Preset, rng: np.random.Generator) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # cma warns that matplotlib is absent
        import cma

    def randn(*shape: int) -> FloatArray:
        return rng.standard_normal(shape)

    options = {
        "popsize": preset.directions,
        "seed": math.nan,  # do not reseed numpy's global generator
        "randn": randn,
        "verbose": -9,
        "verb_log": 0,
        "verb_disp": 0,
        "tolfun": 0.0,
        "tolx": 0.0,
        "tolflatfitness": 10**9,
        "maxiter": preset.iterations,
    }
    return cma.CMAEvolutionStrategy(x0.tolist(), preset.sigma0, options)


def _finite_ranks(costs: FloatArray) -> FloatArray:
    finite = np.isfinite(costs)
    worst = float(np.max(costs[finite])) if np.any(finite) else 0.0
    return np.where(finite, costs, worst + _FAILURE_MARGIN)
