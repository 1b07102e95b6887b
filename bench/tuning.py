"""Benchmark: tuning P, Q, R of all 12 regions on a learned cost, scored by the true cost.

1. A simulated calibrator (``CALIBRATORS["balanced"]``) grades at most 200 responses —
   closed-loop candidates spread over the regions plus synthetic responses — once each
   (noisy grades); label synthesis adds labels for clearly unacceptable features; a cost
   model (``mpctune.costmodel``, ensemble MLP 24-8) is trained on them.
2. Every region is tuned on that learned cost with the ``default`` preset, the ``paper``
   preset (12 regions × 20 initial points × 50 iterations of the paper's constants) and the
   CMA-ES and random-search baselines at the default preset's budget, on 2 worker processes.
3. The tuned controllers are scored with the calibrator's *true* cost, against the default
   tuning (P = Q = I, R = I) and against the best tuning found by optimising the true cost
   directly with a 10× budget (``default`` preset, more initial points and restarts).

``regret_closed = (default − tuned)/(default − best_direct)`` per region, averaged over the
regions; ``regions_improved`` counts regions whose tuned true cost beats the default's.
Last line (for the ``default`` preset):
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
from mpctune.tuning import DEFAULT, FeatureCost, LearnedCost, TuningRun, tune_regions

N_CLOSED_LOOP = 150
N_SYNTHETIC = 50
UNCERTAINTY_PENALTY = 0.5
# 10× the default preset's evaluations: 10× the initial points, 4 restarts, 2.5× iterations.
DIRECT = DEFAULT.with_overrides(
    name="direct-10x",
    n_initial=10 * DEFAULT.n_initial,
    n_restarts=4 * DEFAULT.n_restarts,
    iterations=int(2.5 * DEFAULT.iterations),
)


def train_model(regions: Sequence[Any], calibrator_name: str, seed: int) -> tuple[CostModel, int]:
    """Grade ≤ 200 responses with the calibrator, synthesise labels, train a cost model."""
    rng = np.random.default_rng(seed)
    cal = CALIBRATORS[calibrator_name]
    closed = closed_loop_candidates(regions, N_CLOSED_LOOP, rng)
    synthetic = synthetic_candidates(N_SYNTHETIC, rng)
    F = np.vstack(
        [feature_matrix(closed, EXTENDED), np.vstack([s.features.values for s in synthetic])]
    )
    grades = cal.grade(F, rng)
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
    return train_cost_model(labels, seed=seed), len(F)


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
    args = parser.parse_args()

    regions = list(default_regions().regions)
    t0 = time.perf_counter()
    model, n_grades = train_model(regions, args.calibrator, args.seed)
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
    run, tuned = results["default"]
    print(
        f"tuning wall_s={run.wall_s:.1f} evaluations={run.evaluations} "
        f"regret_closed={regret_closed(default_true, tuned, best):.3f} "
        f"regions_improved={int(np.sum(tuned < default_true))}/12"
    )


if __name__ == "__main__":
    main()
