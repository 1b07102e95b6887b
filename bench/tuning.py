"""Benchmark: tuning P, Q, R of all 12 regions on a learned cost, scored by the true cost.

1. A simulated calibrator (``CALIBRATORS["balanced"]``) grades at most 200 responses, once
   each (noisy grades), and a cost model (``mpctune.costmodel``, ensemble MLP 24-8) is
   trained on them plus label synthesis for clearly unacceptable features.  ``--rounds 1``:
   150 closed-loop candidates spread over the regions and 50 synthetic responses.
   ``--rounds 2`` (default, the paper's expert-in-the-loop idea): 90 + 30 such candidates,
   a cheap tuning on that first model, then 6 grades per region of its proposals (the tuned
   weights and perturbations of them) — 192 grades — and the model retrained on all.
2. Every region is tuned on that learned cost with the ``default`` preset, the ``paper``
   preset (12 regions × 20 initial points × 50 iterations of the paper's constants) and the
   CMA-ES and random-search baselines at the default preset's budget, on 2 worker processes.
3. The tuned controllers are scored with the calibrator's *true* cost, against the default
   tuning (P = Q = I, R = I) and against the best tuning found by optimising the true cost
   directly with a 10× budget (``default`` preset, more initial points and restarts).

Every preset's line gives its own wall time, evaluations and scores (true cost, lower is
better; regions are tuned independently, so the sums add up region by region):

- ``regret_closed_pooled = (Σ default − Σ tuned)/(Σ default − Σ best)``: the share of the
  possible improvement over the default weights that the preset realised, pooled over the 12
  regions (1 = as good as the direct optimum, 0 = no better than the default, < 0 worse);
- ``regret_closed_min``: the same share in the weakest region (a mean of ratios would hide it);
- ``gain_over_best_start = (Σ start − Σ tuned)/(Σ start − Σ best)``, where ``start`` is the
  true cost of the best of the preset's own start points (the lowest learned cost among its
  selected initial points, which for ``default`` include the default weights): what the
  optimisation added beyond picking a start.  0 means the optimiser only picked a start.

A ``fixed-R0.3`` line (P = Q = I, R = 0.3·I in every region, no tuning) shows how much of the
gap a fixed rule closes.  Last line: the paper's procedure at full size (every one of the 20
initial points optimised for 50 iterations with the paper's constants, ≈ 24 000 closed-loop
evaluations, 2 worker processes), its wall time and its own scores:
``tuning wall_s=<s> regret_closed_pooled=<x> regret_closed_min=<y> gain_over_best_start=<g>``

Measured 2026-12-17, full size, seed 0 (shared 2-core machine, load average 9–15; 48 min in
all): default preset 63.5 s, pooled 0.945, min 0.841, gain over best start 0.650; cmaes 0.946
/ 0.895 / 0.658; random 0.895 / 0.709 / 0.328; paper 0.666 / 0.359 / 0.011; fixed R = 0.3·I
0.169 / 0.031; headline ``tuning wall_s=271.5 regret_closed_pooled=0.666
regret_closed_min=0.359 gain_over_best_start=0.011`` (the paper's steps move the weights by
~1e-6, so its result is its best start point).

``--quick`` runs a reduced size (one training round, the direct reference at 2× instead of 10×
the default budget, ``paper-full`` with 5 instead of 20 optimised points) and says so.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpctune.costmodel import CostModel, LabelSet, train_cost_model
from mpctune.expert import (
    CALIBRATORS,
    closed_loop_candidates,
    synthesize_labels,
    synthetic_candidates,
)
from mpctune.features import EXTENDED, feature_matrix
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.sim import step_responses
from mpctune.tuning import (
    DEFAULT,
    PAPER,
    FeatureCost,
    LearnedCost,
    TuningRun,
    random_block_direction,
    tune_regions,
)

N_CLOSED_LOOP = 150
N_SYNTHETIC = 50
# Active round (--rounds 2): 120 candidate grades, then 6 grades per region of the tuner's
# proposals on the first model (its optimum and perturbations of it): 192 grades in all.
N_FIRST = (90, 30)
N_PROPOSALS = 6
PROPOSAL_STEP = 0.5  # Frobenius length of a perturbation in log coordinates
UNCERTAINTY_PENALTY = 0.5
# 10× the default preset's evaluations: 10× the initial points, 4× restarts, 2.5× iterations.
DIRECT = DEFAULT.with_overrides(
    name="direct-10x",
    n_initial=10 * DEFAULT.n_initial,
    n_restarts=4 * DEFAULT.n_restarts,
    iterations=int(2.5 * DEFAULT.iterations),
)
#: Gaps below this (true-cost units) count as none.
GAP_FLOOR = 1e-9
PROBE = DEFAULT.with_overrides(name="probe", n_initial=100, n_restarts=1, iterations=10)
# The procedure at the size DESIGN.md budgets (12 regions × 20 initial points × 50 iterations,
# ≈ 24 000 evaluations): the paper's constants with every initial point optimised.
PAPER_FULL = PAPER.with_overrides(name="paper-full", n_restarts=PAPER.n_initial)


def graded_candidates(
    regions: Sequence[Any], cal: Any, rng: np.random.Generator, n_closed: int, n_synthetic: int
) -> tuple[np.ndarray, np.ndarray]:
    """Features and noisy grades of closed-loop and synthetic candidates."""
    closed = closed_loop_candidates(regions, n_closed, rng)
    synthetic = synthetic_candidates(n_synthetic, rng)
    F = np.vstack(
        [feature_matrix(closed, EXTENDED), np.vstack([s.features.values for s in synthetic])]
    )
    return F, cal.grade(F, rng)


def fit(
    F: np.ndarray, grades: np.ndarray, cal: Any, rng: np.random.Generator, seed: int
) -> CostModel:
    """Train on the calibrator's grades plus label synthesis for unacceptable features."""
    human = LabelSet(F, grades, raters=[cal.name] * len(F), feature_set=EXTENDED)
    syn = synthesize_labels(F, rng, grades=grades, feature_set=EXTENDED)
    labels = human.concat(
        LabelSet(
            syn.features,
            syn.grades,
            raters=["synthesis"] * len(syn),
            kinds=["synthetic"] * len(syn),
            weights=syn.weights,
            feature_set=EXTENDED,
        )
    )
    return train_cost_model(labels, seed=seed)


def proposals(run: TuningRun, rng: np.random.Generator) -> tuple[list[int], list[Weights]]:
    """Each region's tuned weights and perturbations of them (log coordinates)."""
    space = DEFAULT.space()
    owners, weights = [], []
    for result in run.regions:
        X = space.to_params((result.weights.P, result.weights.Q, result.weights.R))
        weights.append(result.weights)
        for _ in range(N_PROPOSALS - 1):
            M = random_block_direction(space.sizes, rng)
            norm = np.sqrt(sum(float(np.sum(m * m)) for m in M))
            shifted = tuple(x + PROPOSAL_STEP * m / norm for x, m in zip(X, M, strict=True))
            weights.append(Weights(*space.to_weights(shifted)))
        owners += [result.region_index] * N_PROPOSALS
    return owners, weights


def train_model(
    regions: Sequence[Any], calibrator_name: str, seed: int, *, rounds: int, workers: int
) -> tuple[CostModel, int]:
    """Grade ≤ 200 responses with the calibrator and train a cost model (1 or 2 rounds)."""
    rng = np.random.default_rng(seed)
    cal = CALIBRATORS[calibrator_name]
    if rounds == 1:
        F, grades = graded_candidates(regions, cal, rng, N_CLOSED_LOOP, N_SYNTHETIC)
        return fit(F, grades, cal, rng, seed), len(F)
    F, grades = graded_candidates(regions, cal, rng, *N_FIRST)
    first = fit(F, grades, cal, rng, seed)
    learned = LearnedCost(model=first, uncertainty_penalty=UNCERTAINTY_PENALTY)
    probe = tune_regions(regions, learned, preset=PROBE, seed=seed + 7, n_workers=workers)
    owners, weights = proposals(probe, rng)
    by_index = {r.index: r for r in regions}
    responses = step_responses([by_index[i] for i in owners], weights)
    F2 = feature_matrix(responses, EXTENDED)
    F, grades = np.vstack([F, F2]), np.concatenate([grades, cal.grade(F2, rng)])
    return fit(F, grades, cal, rng, seed), len(F)


def true_costs(
    regions: Sequence[Any], weights: Sequence[Weights], true_cost: FeatureCost
) -> np.ndarray:
    """The calibrator's true cost of one set of weights per region, shape (12,)."""
    return np.array([true_cost(r, [w])[0] for r, w in zip(regions, weights, strict=True)])


def _weights(run: TuningRun) -> list[Weights]:
    return [r.weights for r in run.regions]


def best_starts(run: TuningRun) -> list[Weights]:
    """Each region's best start point under the tuning objective (lowest learned cost)."""
    return [min(r.restarts, key=lambda rr: rr.start.cost).start.weights for r in run.regions]


@dataclass(frozen=True)
class Scores:
    """True-cost scores of one preset against the default weights and the direct optimum."""

    tuned: np.ndarray
    pooled: float
    minimum: float
    gain_over_start: float

    @classmethod
    def of(
        cls, tuned: np.ndarray, default: np.ndarray, best: np.ndarray, start: np.ndarray | None
    ) -> Scores:
        gap = default - best
        share = np.where(gap > GAP_FLOOR, (default - tuned) / np.maximum(gap, GAP_FLOOR), 0.0)
        # A region whose default is already optimal: closed if the tuned set is no worse.
        share = np.where(gap > GAP_FLOOR, share, np.where(tuned <= default + GAP_FLOOR, 1.0, -1.0))
        gain = np.nan
        if start is not None:
            gain = float((start.sum() - tuned.sum()) / max(start.sum() - best.sum(), GAP_FLOOR))
        return cls(
            tuned=tuned,
            pooled=float((default.sum() - tuned.sum()) / max(gap.sum(), GAP_FLOOR)),
            minimum=float(share.min()),
            gain_over_start=gain,
        )

    def line(self) -> str:
        return (
            f"true mean={self.tuned.mean():.3f} regret_closed_pooled={self.pooled:.3f} "
            f"regret_closed_min={self.minimum:.3f} gain_over_best_start={self.gain_over_start:.3f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--calibrator", default="balanced", choices=sorted(CALIBRATORS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2, choices=(1, 2))
    parser.add_argument("--quick", action="store_true", help="reduced size (see the docstring)")
    args = parser.parse_args()
    direct_preset, full_preset, rounds = DIRECT, PAPER_FULL, args.rounds
    if args.quick:
        direct_preset = DEFAULT.with_overrides(
            name="direct-2x", n_initial=2 * DEFAULT.n_initial, n_restarts=2 * DEFAULT.n_restarts
        )
        full_preset = PAPER.with_overrides(name="paper-full-quick", n_restarts=5)
        rounds = 1
        print(
            f"--quick: rounds=1, direct {direct_preset.name}, "
            f"{full_preset.name} (5 of 20 points optimised)"
        )
    print(f"load average at start: {os.getloadavg()[0]:.2f}")

    regions = list(default_regions().regions)
    t0 = time.perf_counter()
    model, n_grades = train_model(
        regions, args.calibrator, args.seed, rounds=rounds, workers=args.workers
    )
    print(
        f"cost model: {n_grades} grades, trained in {time.perf_counter() - t0:.1f} s, "
        f"test RMSE {model.metrics['test'].rmse:.2f}"
    )
    learned = LearnedCost(model=model, uncertainty_penalty=UNCERTAINTY_PENALTY)
    true_cost = FeatureCost(cost=CALIBRATORS[args.calibrator].true_badness, name=args.calibrator)

    direct = tune_regions(
        regions, true_cost, preset=direct_preset, seed=args.seed + 1, n_workers=args.workers
    )
    default_true = np.array([r.default_cost for r in direct.regions])
    best = np.array([r.cost for r in direct.regions])
    print(
        f"direct (true cost, {direct_preset.evaluations} evaluations/region): wall_s="
        f"{direct.wall_s:.1f} mean default={default_true.mean():.3f} best={best.mean():.3f}"
    )
    fixed = Weights(np.eye(4), np.eye(4), 0.3 * np.eye(3))
    fixed_true = true_costs(regions, [fixed] * len(regions), true_cost)
    print(
        "fixed-R0.3: wall_s=0.0 evaluations=0 "
        + Scores.of(fixed_true, default_true, best, None).line()
    )

    presets: list[Any] = ["paper", "cmaes", "random", "default", full_preset]
    scores: dict[str, Scores] = {}
    wall: dict[str, float] = {}
    for preset in presets:
        run = tune_regions(regions, learned, preset=preset, seed=args.seed, n_workers=args.workers)
        tuned = true_costs(regions, list(_weights(run)), true_cost)
        start = true_costs(regions, best_starts(run), true_cost)
        name = run.preset.name
        scores[name], wall[name] = Scores.of(tuned, default_true, best, start), run.wall_s
        print(
            f"{name}: wall_s={run.wall_s:.1f} evaluations={run.evaluations} "
            f"{scores[name].line()} load={os.getloadavg()[0]:.2f}",
            flush=True,
        )
    head = scores[full_preset.name]
    size = "quick size, not the full procedure" if args.quick else "full size"
    print(
        f"headline: {full_preset.name} ({size}), its own wall time and scores; "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"tuning wall_s={wall[full_preset.name]:.1f} regret_closed_pooled={head.pooled:.3f} "
        f"regret_closed_min={head.minimum:.3f} gain_over_best_start={head.gain_over_start:.3f}"
    )


if __name__ == "__main__":
    main()
