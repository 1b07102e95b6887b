"""Tuning one region: initial batch, restarts from the most promising points, best result.

The work of a region is split so a job service can run it as durable steps:

1. :func:`plan_region` — draw ``n_initial`` random weights (``random_weights``), score them
   and the default tuning as one batch, pick the ``n_restarts`` lowest-cost starts;
2. :func:`run_restart` — optimise from one start (Nesterov–Spokoiny, CMA-ES or random
   search); restarts are independent and may run anywhere;
3. :func:`assemble_region` — keep the best restart as the :class:`RegionTuning`.

:func:`tune_region` does all three in order.  Every random stream is derived from
``(seed, region index, step)`` by :class:`numpy.random.SeedSequence`, so a region's result
depends only on the seed, the preset and the objective — not on which other regions run, in
which order or in which process.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights, random_weights
from mpctune.tuning.baselines import cma_es, random_search
from mpctune.tuning.nesterov import BatchCost, IterationCallback, SearchTrace, nesterov_spokoiny
from mpctune.tuning.objectives import ObjectiveProvenance, RegionObjective
from mpctune.tuning.presets import Preset, get_preset
from mpctune.tuning.space import Point

ProgressCallback = Callable[[int, int, float], None]
"""Progress callback ``(region index, iteration, best cost so far)``; iteration 0 is the
initial batch, then ``1 … n_restarts·iterations`` (restart ``k`` owns the ``k``-th block)."""


@dataclass(frozen=True)
class Start:
    """One selected initial point: restart number, weights, cost."""

    restart: int
    weights: Weights
    cost: float


@dataclass(frozen=True)
class RegionPlan:
    """The initial batch of a region and the starts chosen from it.

    Attributes
    ----------
    region_index : int
        Region 0..11.
    preset : Preset
        Settings.
    seed : int
        Root seed of the run.
    initial_costs : tuple of float
        Costs of the ``n_initial`` random initial points, in draw order.
    default_cost : float
        Cost of ``Weights.default()`` under the objective.
    starts : tuple of Start
        The ``n_restarts`` lowest-cost candidates (the default tuning is a candidate only
        when ``preset.include_default``).
    evaluations : int
        Objective evaluations used (initial batch plus the default).
    """

    region_index: int
    preset: Preset
    seed: int
    initial_costs: tuple[float, ...]
    default_cost: float
    starts: tuple[Start, ...]
    evaluations: int


@dataclass(frozen=True)
class RestartResult:
    """The outcome of optimising from one start.

    Attributes
    ----------
    region_index, restart : int
        Which region and restart.
    method : str
        Optimiser used.
    start : Start
        Where it began.
    weights : Weights
        Best weights found.
    cost : float
        Their cost.
    history : tuple of float
        Best cost after each iteration.
    evaluations : int
        Objective evaluations used.
    """

    region_index: int
    restart: int
    method: str
    start: Start
    weights: Weights
    cost: float
    history: tuple[float, ...]
    evaluations: int


@dataclass(frozen=True)
class RegionTuning:
    """The tuned weights of one region with their provenance.

    Attributes
    ----------
    region_index : int
        Region 0..11.
    theta : tuple of float
        Operating point (n_e [rpm], u_δ [mg/cycle]).
    weights : Weights
        Best weights found (the lowest cost of all evaluations kept).
    cost : float
        Their cost under the objective.
    default_cost : float
        The default tuning's cost under the objective.
    initial_best_cost : float
        Lowest cost of the initial batch (before optimisation).
    restarts : tuple of RestartResult
        Every restart's outcome.
    evaluations : int
        Objective evaluations used for this region.
    preset : Preset
        Settings used.
    seed : int
        Root seed (the region's streams derive from it and the region index).
    provenance : ObjectiveProvenance
        The objective: cost model id/version, feature set, plant.
    wall_s : float
        Wall time [s] (not part of equality).
    """

    region_index: int
    theta: tuple[float, float]
    weights: Weights
    cost: float
    default_cost: float
    initial_best_cost: float
    restarts: tuple[RestartResult, ...]
    evaluations: int
    preset: Preset
    seed: int
    provenance: ObjectiveProvenance
    wall_s: float = field(default=0.0, compare=False)

    @property
    def improvement(self) -> float:
        """``default_cost − cost`` (positive: better than the default tuning)."""
        return self.default_cost - self.cost

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (weights, scores, preset, seed, provenance)."""
        return {
            "region": self.region_index,
            "theta": list(self.theta),
            **self.weights.to_dict(),
            "eigenvalues": {
                k: np.linalg.eigvalsh(getattr(self.weights, k)).tolist() for k in "PQR"
            },
            "score_default": self.default_cost,
            "score_tuned": self.cost,
            "score_initial_best": self.initial_best_cost,
            "evaluations": self.evaluations,
            "preset": self.preset.name,
            "seed": self.seed,
            "provenance": self.provenance.to_dict(),
            "wall_s": self.wall_s,
        }


def stream(seed: int, region_index: int, step: int) -> np.random.Generator:
    """The random stream of one step of one region (step 0: initial batch; k+1: restart k)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(region_index, step)))


def plan_region(
    region: Any, objective: RegionObjective, *, preset: str | Preset = "default", seed: int
) -> RegionPlan:
    """Score the initial batch of a region and choose the starts (step 1).

    Parameters
    ----------
    region : Region
        The operating region (``mpctune.plant.Region``).
    objective : RegionObjective
        Batch objective.
    preset : str or Preset
        Settings (``"default"``, ``"paper"``, ``"cmaes"``, ``"random"`` or a Preset).
    seed : int
        Root seed.

    Returns
    -------
    RegionPlan
    """
    p = get_preset(preset)
    rng = stream(seed, region.index, 0)
    candidates = [random_weights(rng) for _ in range(p.n_initial)]
    costs = _costs(objective, region, [Weights.default(), *candidates])
    default_cost, initial = float(costs[0]), costs[1:]
    pool = list(zip(candidates, initial, strict=True))
    if p.include_default:
        pool.insert(0, (Weights.default(), default_cost))
    order = np.argsort([c for _, c in pool], kind="stable")[: p.n_restarts]
    starts = tuple(Start(k, pool[i][0], float(pool[i][1])) for k, i in enumerate(order))
    return RegionPlan(
        region_index=int(region.index),
        preset=p,
        seed=seed,
        initial_costs=tuple(float(c) for c in initial),
        default_cost=default_cost,
        starts=starts,
        evaluations=len(costs),
    )


def run_restart(
    region: Any,
    objective: RegionObjective,
    plan: RegionPlan,
    restart: int,
    *,
    progress: ProgressCallback | None = None,
) -> RestartResult:
    """Optimise from the plan's start number ``restart`` (step 2).

    Parameters
    ----------
    region : Region
        The plan's region.
    objective : RegionObjective
        Batch objective (the plan's).
    plan : RegionPlan
        From :func:`plan_region`.
    restart : int
        ``0 … n_restarts − 1``.
    progress : callable, optional
        ``(region index, iteration, best cost)``.

    Returns
    -------
    RestartResult
    """
    if region.index != plan.region_index or not 0 <= restart < len(plan.starts):
        raise InvalidInputError(f"no restart {restart} of region {region.index} in this plan")
    p, start = plan.preset, plan.starts[restart]
    rng = stream(plan.seed, plan.region_index, restart + 1)
    trace = _optimise(
        lambda points: _costs(objective, region, [Weights(*x) for x in points]),
        start,
        p,
        rng,
        _iteration_reporter(progress, plan.region_index, restart * p.iterations),
    )
    return RestartResult(
        region_index=plan.region_index,
        restart=restart,
        method=p.method,
        start=start,
        weights=Weights(*trace.best),
        cost=trace.best_cost,
        history=trace.history,
        evaluations=trace.evaluations,
    )


def assemble_region(
    region: Any,
    plan: RegionPlan,
    restarts: list[RestartResult] | tuple[RestartResult, ...],
    provenance: ObjectiveProvenance,
    *,
    wall_s: float = 0.0,
) -> RegionTuning:
    """Keep the best of the restarts (step 3); ties go to the lower restart number."""
    done = tuple(sorted(restarts, key=lambda r: r.restart))
    if [r.restart for r in done] != list(range(len(plan.starts))):
        raise InvalidInputError("every restart of the plan is needed exactly once")
    best = min(done, key=lambda r: (r.cost, r.restart))
    return RegionTuning(
        region_index=plan.region_index,
        theta=(float(region.theta[0]), float(region.theta[1])),
        weights=best.weights,
        cost=best.cost,
        default_cost=plan.default_cost,
        initial_best_cost=min(s.cost for s in plan.starts),
        restarts=done,
        evaluations=plan.evaluations + sum(r.evaluations for r in done),
        preset=plan.preset,
        seed=plan.seed,
        provenance=provenance,
        wall_s=wall_s,
    )


def tune_region(
    region: Any,
    objective: RegionObjective,
    *,
    preset: str | Preset = "default",
    seed: int,
    progress: ProgressCallback | None = None,
    **overrides: Any,
) -> RegionTuning:
    """Tune P, Q, R of one region: plan, all restarts, best result.

    Parameters
    ----------
    region : Region
        The operating region.
    objective : RegionObjective
        E.g. :class:`~mpctune.tuning.LearnedCost` or :class:`~mpctune.tuning.FeatureCost`.
    preset : str or Preset
        Settings; ``overrides`` (e.g. ``n_initial=20, iterations=50``) change fields.
    seed : int
        Root seed: same seed, same result.
    progress : callable, optional
        ``(region index, iteration, best cost)``.

    Returns
    -------
    RegionTuning
    """
    t0 = time.perf_counter()
    p = get_preset(preset, **overrides)
    plan = plan_region(region, objective, preset=p, seed=seed)
    if progress is not None:
        progress(plan.region_index, 0, min(s.cost for s in plan.starts))
    results = [
        run_restart(region, objective, plan, k, progress=progress) for k in range(len(plan.starts))
    ]
    return assemble_region(
        region, plan, results, objective.provenance, wall_s=time.perf_counter() - t0
    )


def _optimise(
    cost: BatchCost,
    start: Start,
    preset: Preset,
    rng: np.random.Generator,
    on_iteration: IterationCallback | None,
) -> SearchTrace:
    x0: Point = (start.weights.P, start.weights.Q, start.weights.R)
    if preset.method == "nesterov":
        return nesterov_spokoiny(
            cost, x0, preset, rng, start_cost=start.cost, on_iteration=on_iteration
        )
    if preset.method == "cmaes":
        return cma_es(cost, x0, preset, rng, start_cost=start.cost, on_iteration=on_iteration)
    return random_search(
        cost,
        _random_point,
        preset,
        rng,
        start=x0,
        start_cost=start.cost,
        on_iteration=on_iteration,
    )


def _random_point(rng: np.random.Generator) -> Point:
    w = random_weights(rng)
    return (w.P, w.Q, w.R)


def _costs(objective: RegionObjective, region: Any, weights: list[Weights]) -> np.ndarray:
    values = np.asarray(objective(region, weights), dtype=np.float64)
    if values.shape != (len(weights),):
        raise InvalidInputError(f"objective returned shape {values.shape} for {len(weights)}")
    return np.where(np.isfinite(values), values, np.inf)


def _iteration_reporter(
    progress: ProgressCallback | None, region_index: int, offset: int
) -> IterationCallback | None:
    if progress is None:
        return None

    def report(j: int, best: float) -> None:
        progress(region_index, offset + j + 1, best)

    return report
