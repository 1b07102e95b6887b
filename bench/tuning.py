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

``regret_closed = (default − tuned)/(default − best_direct)`` per region, averaged over the
regions; ``regions_improved`` counts regions whose tuned true cost beats the default's.
Last line: ``wall_s`` and ``evaluations`` of the paper's procedure at full size (every one of
the 20 initial points optimised for 50 iterations, ≈ 24 000 closed-loop evaluations, 2 worker
processes); ``regret_closed`` and ``regions_improved`` of the ``default`` preset:
``tuning wall_s=<s> evaluations=<n> regret_closed=<fraction> regions_improved=<k>/12``
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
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


def true_scores(run: TuningRun, regions: Sequence[Any], true_cost: FeatureCost) -> np.ndarray:
    """The calibrator's true cost of each region's tuned weights, shape (12,)."""
    return np.array([true_cost(r, [w])[0] for r, w in zip(regions, _weights(run), strict=True)])


def _weights(run: TuningRun) -> list[Weights]:
    return [r.weights for r in run.regions]


def regret_closed(default: np.ndarray, tuned: np.ndarray, best: np.ndarray) -> float:
    """Mean over regions of ``(default − tuned)/(default − best)``."""
    return float(np.mean((default - tuned) / (default - best)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--calibrator", default="balanced", choices=sorted(CALIBRATORS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2, choices=(1, 2))
    args = parser.parse_args()

    regions = list(default_regions().regions)
    t0 = time.perf_counter()
    model, n_grades = train_model(
        regions, args.calibrator, args.seed, rounds=args.rounds, workers=args.workers
    )
    print(
        f"cost model: {n_grades} grades, trained in {time.perf_counter() - t0:.1f} s, "
        f"test RMSE {model.metrics['test'].rmse:.2f}"
    )
    learned = LearnedCost(model=model, uncertainty_penalty=UNCERTAINTY_PENALTY)
    true_cost = FeatureCost(cost=CALIBRATORS[args.calibrator].true_badness, name=args.calibrator)

    direct = tune_regions(
        regions, true_cost, preset=DIRECT, seed=args.seed + 1, n_workers=args.workers
    )
    default_true = np.array([r.default_cost for r in direct.regions])
    best = np.array([r.cost for r in direct.regions])
    print(
        f"direct (true cost, {DIRECT.evaluations} evaluations/region): wall_s="
        f"{direct.wall_s:.1f} mean default={default_true.mean():.3f} best={best.mean():.3f}"
    )

    results: dict[str, tuple[TuningRun, np.ndarray]] = {}
    for preset in ("paper", "cmaes", "random", "default"):
        run = tune_regions(regions, learned, preset=preset, seed=args.seed, n_workers=args.workers)
        tuned = true_scores(run, regions, true_cost)
        results[preset] = (run, tuned)
        print(
            f"{preset}: wall_s={run.wall_s:.1f} evaluations={run.evaluations} "
            f"true mean={tuned.mean():.3f} "
            f"regret_closed={regret_closed(default_true, tuned, best):.3f} "
            f"regions_improved={int(np.sum(tuned < default_true))}/12"
        )
    full = tune_regions(regions, learned, preset=PAPER_FULL, seed=args.seed, n_workers=args.workers)
    print(f"paper-full: wall_s={full.wall_s:.1f} evaluations={full.evaluations}")
    run, tuned = results["default"]
    print(
        f"tuning wall_s={full.wall_s:.1f} evaluations={full.evaluations} "
        f"regret_closed={regret_closed(default_true, tuned, best):.3f} "
        f"regions_improved={int(np.sum(tuned < default_true))}/12"
    )


if __name__ == "__main__":
    main()
