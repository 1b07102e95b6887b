"""Benchmark: expert feedback rounds — the calibrator grades what the tuner proposes.

For each of two simulated calibrators (``balanced`` and ``egr_focused``), with their usual
grade noise and with it raised to 0.7 grade points (``_noisy``), on the design model:

1. **Campaign** (``mpctune.campaign``), a budget of 150 answers (grades + comparisons):
   a cold start of closed-loop candidates of random tunings spread over the regions (some
   graded twice: repeat probes), then rounds of train (rater effects, label synthesis,
   comparisons) → tune every region → propose (per region the optimistic pick, near-optimal
   alternatives, the most uncertain good responses; grades and comparisons against the
   region's champion; budget split by need) → the calibrator answers.  The delivered result
   per region is the pessimistic pick among the final tuning's candidates and the responses
   shown (those scored with the answers about them).
2. **Single round** of the same run: the 150 answers all spent as grades of closed-loop
   candidates of random tunings, one model, one tuning (as ``bench/tuning.py --rounds 1``).

Both are judged by the calibrator's *true* cost against the best found by optimising that
cost directly (the ``default`` preset with 10× its budget): per region
``gap_closed = (default − delivered)/(default − best_direct)``.  ``rho_top_quartile`` is the
Spearman ρ of the final campaign model on the best quartile (by true grade) of a fresh
held-out set of closed-loop candidates.  Every figure is the lower over the calibrators.

Last line:
``campaign grades=<n> gap_closed_median=<x> gap_closed_min=<y> gap_closed_median_noisy=<z>
rho_top_quartile=<q>``

Measured at full size (2026-12-18, 12 regions, 150 answers, direct reference 10× the
default preset, both calibrators in one invocation, ``--workers 1``; shared machine, load
average 2–4), after shown responses came to be scored with the answers about them
(:mod:`mpctune.campaign.evidence`):

==================  =================================  ======================  ==========
calibrator          campaign median / min, ρ_top        single round            seed
==================  =================================  ======================  ==========
balanced            0.937 / 0.749, ρ_top 0.854          0.930 / 0.526           0
balanced, 0.7       0.964 / 0.556                       0.953 / 0.562           0
egr_focused         0.983 / 0.892, ρ_top 0.694          0.949 / 0.800           0
egr_focused, 0.7    0.977 / 0.864                       0.965 / 0.877           0
balanced            0.964 / 0.700, ρ_top 0.878          0.901 / 0.593           1
balanced, 0.7       0.955 / 0.559                       0.902 / 0.564           1
egr_focused         0.967 / 0.923, ρ_top 0.871          0.956 / 0.935           1
egr_focused, 0.7    0.963 / 0.930                       0.958 / 0.869           1
balanced            0.960 / 0.758, ρ_top 0.816          0.943 / 0.707           2
balanced, 0.7       0.954 / 0.608                       0.957 / 0.749           2
egr_focused         0.981 / 0.889, ρ_top 0.916          0.904 / 0.795           2
egr_focused, 0.7    0.983 / 0.878                       0.937 / 0.798           2
==================  =================================  ======================  ==========

Last lines: seed 0 ``campaign grades=150 gap_closed_median=0.937 gap_closed_min=0.749
gap_closed_median_noisy=0.964 rho_top_quartile=0.694``; seed 1 ``... 0.964 ... 0.700 ...
0.955 ... 0.871``; seed 2 ``... 0.960 ... 0.758 ... 0.954 ... 0.816``.  The code before
that change, same machine (``balanced``, usual noise): seed 0 0.974 / 0.613, ρ_top 0.866;
seed 1 0.965 / 0.540, 0.863; seed 2 0.971 / 0.594, 0.851.  Short of the targets: the
weakest region on every seed (regions 4 and 8 of ``balanced``, whose default weights are
already good), the median on seed 0, and ρ_top on seed 0 (``egr_focused``; the same ledger
retrained with four other training seeds gives 0.64–0.78).  The rounds' models over-predict what
they propose (the ``over-prediction`` of each round's log line): by 0.3–2.6 grade points on
average in rounds 2–4, with single predictions of 11–12.8 above the top of the scale.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mpctune.campaign import (
    EvidenceConfig,
    Ledger,
    ProposalConfig,
    RoundSummary,
    StoppingRule,
    deliver,
    pair_accuracy,
    propose_round,
    region_candidates,
    stage_plan,
    stop_reason,
)
from mpctune.costmodel import CostModel, LabelSet, TrainConfig
from mpctune.costmodel.metrics import top_spearman
from mpctune.costmodel.raters import train_with_rater_effects
from mpctune.expert import (
    CALIBRATORS,
    SimulatedCalibrator,
    closed_loop_candidates,
    synthesize_labels,
)
from mpctune.features import EXTENDED, feature_matrix
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.tuning import DEFAULT, FeatureCost, LearnedCost, tune_regions

CALIBRATOR_NAMES = ("balanced", "egr_focused")
NOISY = 0.7
BUDGET = 150
COLD_START = 60  # answers of the cold start (of which REPEATS are repeat probes)
REPEATS = 6
ROUNDS = 4  # feedback rounds after the cold start share the rest of the budget
DIRECT = DEFAULT.with_overrides(
    name="direct-10x",
    n_initial=10 * DEFAULT.n_initial,
    n_restarts=4 * DEFAULT.n_restarts,
    iterations=int(2.5 * DEFAULT.iterations),
)
ROUND_PRESET = DEFAULT.with_overrides(name="round", n_initial=100, iterations=15)
PROPOSALS = ProposalConfig(kappa_up=1.0, kappa_down=1.0, near=1.0, min_per_region=1)
N_HELD_OUT = 400
TRAIN = TrainConfig(test_fraction=0.0)
# The direct-optimisation reference is the costliest part and does not depend on the
# campaign: it is kept per (calibrator, seed, regions, preset) under bench/out/.
CACHE = Path(__file__).resolve().parent / "out" / "campaign-direct"


def direct_reference(
    regions: Sequence[Any], name: str, seed: int, preset: Any, workers: int
) -> tuple[np.ndarray, np.ndarray]:
    """True cost of the default tuning and of the best direct tuning per region."""
    indices = [int(r.index) for r in regions]
    key = f"{name}-s{seed}-r{'_'.join(map(str, indices))}-{preset.name}-{preset.evaluations}"
    path = CACHE / f"{key}.json"
    if path.exists():
        data = json.loads(path.read_text())
        return np.array(data["default"]), np.array(data["best"])
    true_cost = FeatureCost(cost=CALIBRATORS[name].true_badness, name=name)
    direct = tune_regions(regions, true_cost, preset=preset, seed=seed + 1, n_workers=workers)
    default = [r.default_cost for r in direct.regions]
    best = [r.cost for r in direct.regions]
    CACHE.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"default": default, "best": best}))
    return np.array(default), np.array(best)


@dataclass(frozen=True)
class Outcome:
    """Per-region gap closed by one procedure, and the final model."""

    gap: np.ndarray
    model: CostModel
    answers: int
    rounds: int


def fit(ledger: Ledger, rng: np.random.Generator, seed: int) -> CostModel:
    """Cost model on the ledger: rater effects, comparisons, label synthesis."""
    human = ledger.labels(EXTENDED)
    assert human is not None
    syn = synthesize_labels(human.features, rng, grades=human.grades, feature_set=EXTENDED)
    labels = human
    if len(syn):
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
    # As the campaign job's train rounds: no test split (each round checks the previous
    # model on the new answers instead).
    return train_with_rater_effects(
        labels, comparisons=ledger.comparisons(), config=TRAIN, seed=seed, rounds=1
    )


def cold_start(
    ledger: Ledger,
    regions: Sequence[Any],
    cal: SimulatedCalibrator,
    n: int,
    repeats: int,
    rng: np.random.Generator,
) -> None:
    """Grade ``n − repeats`` random closed-loop candidates, then ``repeats`` of them again."""
    responses = closed_loop_candidates(regions, n - repeats, rng)
    F = feature_matrix(responses, EXTENDED)
    grades = cal.grade(F, rng)
    keys = []
    for resp, f, g in zip(responses, F, grades, strict=True):
        key = ledger.add_response(resp.region_index, resp.weights, f, round=0, source="cold")
        ledger.add_grade(key, float(g), rater=cal.name, round=0)
        keys.append(key)
    for key in rng.choice(keys, size=repeats, replace=False):
        g = cal.grade(ledger.responses[int(key)].features[None, :], rng)[0]
        ledger.add_grade(int(key), float(g), rater=cal.name, round=0)


def answer(
    staged: list[Any], ledger: Ledger, cal: SimulatedCalibrator, rng: np.random.Generator, r: int
) -> None:
    """The simulated calibrator grades and compares the staged items."""
    for proposal, key in staged:
        F = ledger.responses[key].features[None, :]
        if proposal.kind == "grade":
            ledger.add_grade(key, float(cal.grade(F, rng)[0]), rater=cal.name, round=r)
        else:
            champ = ledger.responses[proposal.against].features[None, :]
            outcome = str(cal.prefer(F, champ, rng)[0])
            ledger.add_comparison(key, proposal.against, outcome, rater=cal.name, round=r)


def gap_closed(
    regions: Sequence[Any],
    weights: dict[int, Weights],
    true_cost: FeatureCost,
    default: np.ndarray,
    best: np.ndarray,
) -> np.ndarray:
    """Per region ``(default − delivered)/(default − best)``."""
    tuned = np.array([true_cost(r, [weights[int(r.index)]])[0] for r in regions])
    return np.asarray((default - tuned) / (default - best))


def run_campaign(
    regions: Sequence[Any],
    cal: SimulatedCalibrator,
    seed: int,
    *,
    budget: int,
    workers: int,
    log: bool,
    evidence: EvidenceConfig,
) -> tuple[dict[int, Weights], CostModel, Ledger, int]:
    """A campaign with a simulated calibrator; returns delivered weights, final model, the
    ledger of every answer and the number of rounds."""
    started = time.perf_counter()
    rng = np.random.default_rng(seed)
    ledger = Ledger()
    n_cold = max(len(regions), round(budget * COLD_START / BUDGET))
    cold_start(ledger, regions, cal, n_cold, max(1, round(n_cold * REPEATS / COLD_START)), rng)
    # The benchmark spends the whole budget (the figures are at 150 answers): only the
    # budget stops it, the convergence and agreement tests of the rule are switched off.
    rule = StoppingRule(budget=budget, patience=ROUNDS + 1, agreement_std=0.0)
    per_round = int(np.ceil((budget - ledger.n_answers) / ROUNDS))
    history = [RoundSummary(0, ledger.n_answers, (0.0,), (10.0,))]
    model = fit(ledger, rng, seed)
    r = 0
    while stop_reason(rule, history) is None:
        r += 1
        run = tune_regions(
            regions,
            LearnedCost(model=model),
            preset=ROUND_PRESET,
            seed=seed + r,
            n_workers=workers,
        )
        cands = region_candidates(run, regions, model, rng)
        config = replace(PROPOSALS, evidence=evidence)
        plan = propose_round(
            cands, ledger, model, min(per_round, budget - ledger.n_answers), config
        )
        staged = stage_plan(plan, cands, ledger, round=r)
        # How far the round's model over-predicts what it proposes (the optimiser's curse
        # that the delivery's model_error stands for), against the calibrator's true grade.
        F_staged = np.vstack([ledger.responses[k].features for _, k in staged])
        curse = model.predict_grade(F_staged) - cal.true_grade(F_staged)
        answer(staged, ledger, cal, rng, r)
        accuracy = pair_accuracy(model, ledger, r)
        model = fit(ledger, rng, seed)
        shown = [deliver(c.rescored(model), ledger, model, evidence=evidence) for c in cands]
        history.append(
            RoundSummary(
                r, len(plan), tuple(d.mean for d in shown), tuple(d.std for d in shown), accuracy
            )
        )
        if log:
            print(
                f"  round {r}: answers={ledger.n_answers} pair_acc={accuracy:.2f} "
                f"over-prediction mean={curse.mean():.2f} rms={np.sqrt(np.mean(curse**2)):.2f} "
                f"delivered mean={np.mean([d.mean for d in shown]):.2f} "
                f"alloc={sorted(plan.allocation.values(), reverse=True)} "
                f"t={time.perf_counter() - started:.0f}s",
                flush=True,
            )
    final = tune_regions(
        regions, LearnedCost(model=model), preset=DEFAULT, seed=seed + 100, n_workers=workers
    )
    cands = region_candidates(final, regions, model, rng)
    delivered = {c.region_index: deliver(c, ledger, model, evidence=evidence) for c in cands}
    if log:
        print(
            "  delivered: "
            + " ".join(f"{d.source}:{d.confidence:.2f}" for d in delivered.values()),
            flush=True,
        )
    return {i: d.weights for i, d in delivered.items()}, model, ledger, r


def run_single(
    regions: Sequence[Any], cal: SimulatedCalibrator, seed: int, *, budget: int, workers: int
) -> dict[int, Weights]:
    """All answers as grades of random closed-loop candidates; one model, one tuning."""
    rng = np.random.default_rng(seed)
    ledger = Ledger()
    cold_start(ledger, regions, cal, budget, 0, rng)
    model = fit(ledger, rng, seed)
    run = tune_regions(
        regions, LearnedCost(model=model), preset=DEFAULT, seed=seed + 100, n_workers=workers
    )
    return run.weights_by_region


def held_out_rho_top(
    model: CostModel, regions: Sequence[Any], cal: SimulatedCalibrator, seed: int
) -> float:
    """ρ of the model on the best quartile (true grade) of fresh closed-loop candidates."""
    rng = np.random.default_rng(seed + 999)
    F = feature_matrix(closed_loop_candidates(regions, N_HELD_OUT, rng), EXTENDED)
    rho, _ = top_spearman(model.predict_grade(F), cal.true_grade(F))
    return rho


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--regions", type=int, default=12, help="first n regions (develop)")
    parser.add_argument("--calibrators", default=",".join(CALIBRATOR_NAMES))
    parser.add_argument("--variants", default="usual,noisy", help="usual, noisy or both")
    parser.add_argument("--no-single", action="store_true", help="skip the single round")
    parser.add_argument(
        "--direct-scale", type=float, default=10.0, help="direct budget ÷ default preset's"
    )
    parser.add_argument(
        "--model-error",
        type=float,
        default=EvidenceConfig().model_error,
        help="τ of the delivery and champions [grade points] (mpctune.campaign.evidence)",
    )
    parser.add_argument(
        "--save", type=Path, default=None, help="pickle each campaign's ledger and model here"
    )
    args = parser.parse_args()

    regions = list(default_regions().regions)[: args.regions]
    budget = round(BUDGET * len(regions) / 12)
    figures: dict[str, dict[str, float]] = {}
    t0 = time.perf_counter()
    for name in args.calibrators.split(","):
        base = CALIBRATORS[name]
        true_cost = FeatureCost(cost=base.true_badness, name=name)
        scale = args.direct_scale
        preset = DIRECT.with_overrides(
            name=f"direct-{scale:g}x",
            n_initial=int(scale * DEFAULT.n_initial),
            n_restarts=max(1, int(0.4 * scale * DEFAULT.n_restarts)),
            iterations=int(max(1.0, 0.25 * scale) * DEFAULT.iterations),
        )
        default, best = direct_reference(regions, name, args.seed, preset, args.workers)
        print(
            f"{name}: direct best mean={best.mean():.3f} default mean={default.mean():.3f} "
            f"({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )
        out: dict[str, float] = {}
        variants = {"usual": ("", base), "noisy": ("_noisy", base.with_noise(NOISY))}
        for label, cal in (variants[v] for v in args.variants.split(",")):
            weights, model, ledger, rounds = run_campaign(
                regions,
                cal,
                args.seed,
                budget=budget,
                workers=args.workers,
                log=True,
                evidence=EvidenceConfig(model_error=args.model_error),
            )
            n = ledger.n_answers
            if args.save is not None:
                args.save.mkdir(parents=True, exist_ok=True)
                with open(args.save / f"{name}{label}-s{args.seed}.pkl", "wb") as fh:
                    pickle.dump({"ledger": ledger, "model": model, "weights": weights}, fh)
            gap = gap_closed(regions, weights, true_cost, default, best)
            out[f"median{label}"], out[f"min{label}"] = float(np.median(gap)), float(gap.min())
            out["grades"] = n
            line = (
                f"  campaign{label}: answers={n} rounds={rounds} gap median={np.median(gap):.3f} "
                f"min={gap.min():.3f} regions≥0.95={int(np.sum(gap >= 0.95))}"
            )
            if not label:
                out["rho_top"] = held_out_rho_top(model, regions, base, args.seed)
                line += f" rho_top={out['rho_top']:.3f}"
            print(line + f" ({time.perf_counter() - t0:.0f} s)", flush=True)
            print("    per region: " + " ".join(f"{g:.2f}" for g in gap), flush=True)
            if not args.no_single:
                single = run_single(regions, cal, args.seed, budget=budget, workers=args.workers)
                g1 = gap_closed(regions, single, true_cost, default, best)
                out[f"single_median{label}"] = float(np.median(g1))
                out[f"single_min{label}"] = float(g1.min())
                print(
                    f"  single round{label}: answers={budget} gap median={np.median(g1):.3f} "
                    f"min={g1.min():.3f} ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
        figures[name] = out

    def low(key: str) -> float:
        # A figure not measured in this invocation (--variants) prints as nan.
        return min(f.get(key, float("nan")) for f in figures.values())

    load = os.getloadavg()
    print(
        f"wall {time.perf_counter() - t0:.0f} s; "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
    if not args.no_single:
        print(
            f"single-round grades={budget} gap_closed_median={low('single_median'):.3f} "
            f"gap_closed_min={low('single_min'):.3f} "
            f"gap_closed_median_noisy={low('single_median_noisy'):.3f}"
        )
    print(
        f"campaign grades={int(max(f['grades'] for f in figures.values()))} "
        f"gap_closed_median={low('median'):.3f} gap_closed_min={low('min'):.3f} "
        f"gap_closed_median_noisy={low('median_noisy'):.3f} rho_top_quartile={low('rho_top'):.3f}"
    )


if __name__ == "__main__":
    main()
