"""Benchmark: do controllers tuned on the twin survive the engine (the higher-fidelity plant)?

1. A simulated calibrator grades as many design-model responses as the demo does (120
   closed-loop candidates and 60 synthetic responses, noisy grades) and a cost model is
   trained on them (``bench/tuning.py``'s ``graded_candidates`` / ``fit``).
2. Every region is tuned on that learned cost with the ``default`` preset twice: on the
   design model alone (``design``, the product before this benchmark existed) and on the
   ``robust`` plant set (design model, higher-fidelity plant, three lagged/perturbed design
   models; mean of the costs; ``--aggregate`` changes the rule), both with the controller
   option under test (``--offset-free``; off by default, as in tune jobs).  The robust set
   is then polished on the higher-fidelity plant as a tune job does by default
   (:mod:`mpctune.tuning.polish`, ``--polish-candidates``, ``--polish-rounds``), then moved
   repaired where a region takes over from other operating points worse than the default
   weights would (:mod:`mpctune.tuning.entry`, ``--entry-candidates``; 0, the default,
   skips it as tune jobs do), then
   moved back toward the default weights where the EUDC there needs it (``--no-fallback``
   skips this); ``robust-search`` is the set before the polish, ``robust-polish`` after it,
   ``robust-entry`` after the entry repair and ``robust`` after the fallback.
3. Both tuned sets are judged by the calibrator's *true* cost on the higher-fidelity plant
   (``wahlstrom``) and on the design model, against the default weights (P = Q = I, R = I)
   under the same controller and against the best tuning found by optimising the true cost
   directly on that plant (``default`` preset with 4× the initial points and 2× the restarts;
   ``--direct-initial-factor`` / ``--direct-restart-factor`` change the multiples).

The true cost is the calibrator's hidden cost c(f) (``SimulatedCalibrator.hidden_cost``); its
grade is 10·exp(−c), so the grade-scale badness 10 − grade orders every response the same way
but saturates at 10 once c > 4, as most higher-fidelity responses of the default weights do
(it cannot tell "bad" from "terrible", so a gap measured on it is noise).  The direct
reference optimises c; gaps are printed on both scales, the headline on c.

Per plant: ``regions_improved`` (tuned true cost below the default's), the median over regions
of ``gap_closed = (default − tuned)/(default − best)`` (negative when worse than the default),
``chatter`` (regions whose tuned step response carries a chattering flag), the EUDC EGR-rate
RMS error ratio tuned/default, and the CPU time of one higher-fidelity step response over one
design-model step response (median over the 12 tuned weights, ``time.process_time``, same run).
Last line (the robust set, polished and fallen back, judged on the higher-fidelity plant):
``transfer regions_improved_hifi=<k>/12 gap_closed_hifi_median=<x> chatter_hifi=<k>/12
eudc_egr_rms_ratio_hifi=<r> hifi_step_ratio=<t>``
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any

import numpy as np

from mpctune.expert import CALIBRATORS
from mpctune.features import response_features
from mpctune.mpc import OffsetFree, Weights
from mpctune.plant import default_regions
from mpctune.plant.plantset import plant_set
from mpctune.sim import cycle_run, step_response
from mpctune.tuning import (
    DEFAULT,
    FeatureCost,
    LearnedCost,
    fall_back,
    polish_set,
    repair_entries,
    target_plant,
    tune_regions,
)
from mpctune.tuning.parallel import process_pool
from mpctune.tuning.polish import FALLBACK_CALM

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tuning import fit, graded_candidates  # the sibling benchmark's helpers

N_CLOSED_LOOP, N_SYNTHETIC = 120, 60  # the demo's grades
UNCERTAINTY_PENALTY = 0.5


def direct_preset(initial_factor: int, restart_factor: int) -> Any:
    """The direct reference's budget: the default preset's starts and restarts scaled."""
    return DEFAULT.with_overrides(
        name="direct",
        n_initial=initial_factor * DEFAULT.n_initial,
        n_restarts=restart_factor * DEFAULT.n_restarts,
    )


JUDGED = ("wahlstrom", "airpath4")


def _kwargs(option: OffsetFree | None) -> dict[str, Any]:
    return {} if option is None else {"offset_free": option}


def chattering(region: Any, w: Weights, plant: str, option: OffsetFree | None) -> bool:
    """Whether the step response of ``w`` on ``plant`` carries a chattering flag."""
    f = response_features(step_response(region, w, plant=plant, **_kwargs(option)))
    return f.failure is not None and any(f.failure.chattering)


def egr_rms(weights: dict[int, Weights], plant: str, option: OffsetFree | None) -> float:
    """EUDC EGR-rate RMS tracking error of a controller set (by region index) on ``plant``
    (regions not given keep the default weights)."""
    run = cycle_run(weights, plant=plant, **_kwargs(option))
    return float(run.tracking.egr_rms)


def step_cpu_ratio(regions: list[Any], weights: list[Weights], option: OffsetFree | None) -> float:
    """Median over regions of CPU(hifi step) / CPU(design step), same weights, 3 repeats."""
    ratios = []
    for region, w in zip(regions, weights, strict=True):
        cpu = {}
        for plant in ("airpath4", "wahlstrom"):
            step_response(region, w, plant=plant, **_kwargs(option))  # warm (compiled)
            times = []
            for _ in range(3):
                t0 = time.process_time()
                step_response(region, w, plant=plant, **_kwargs(option))
                times.append(time.process_time() - t0)
            cpu[plant] = float(np.median(times))
        ratios.append(cpu["wahlstrom"] / cpu["airpath4"])
    return float(np.median(ratios))


def _badness(c: np.ndarray) -> np.ndarray:
    """Grade-scale badness 10 − 10·exp(−c) of hidden costs ``c``."""
    return np.asarray(10.0 - 10.0 * np.exp(-c))


def judge(
    name: str,
    regions: list[Any],
    weights: list[Weights],
    cal: Any,
    option: OffsetFree | None,
    references: dict[str, tuple[np.ndarray, np.ndarray]],
) -> dict[str, dict[str, float]]:
    """Figures of one tuned set on each judged plant (printed; returned for the headline)."""
    out: dict[str, dict[str, float]] = {}
    default_w = {int(r.index): Weights.default() for r in default_regions()}
    by_index = default_w | {int(r.index): w for r, w in zip(regions, weights, strict=True)}
    for plant in JUDGED:
        true = FeatureCost(plant=plant, cost=cal.hidden_cost, name=cal.name, offset_free=option)
        tuned = np.array([true(r, [w])[0] for r, w in zip(regions, weights, strict=True)])
        default, best = references[plant]
        gap = (default - tuned) / np.maximum(default - best, 1e-9)
        gap_grade = (_badness(default) - _badness(tuned)) / np.maximum(
            _badness(default) - _badness(best), 1e-9
        )
        pairs = zip(regions, weights, strict=True)
        chatter = sum(chattering(r, w, plant, option) for r, w in pairs)
        ratio = egr_rms(by_index, plant, option) / egr_rms(default_w, plant, option)
        figures = {
            "improved": int(np.sum(tuned < default - 1e-9 * np.abs(default))),
            "n": len(regions),
            "gap_median": float(np.median(gap)),
            "gap_min": float(np.min(gap)),
            "chatter": int(chatter),
            "eudc_ratio": ratio,
        }
        out[plant] = figures
        print(
            f"{name} on {plant}: regions_improved={figures['improved']}/{len(regions)} "
            f"gap_closed median={figures['gap_median']:.3f} min={figures['gap_min']:.3f} "
            f"chatter={figures['chatter']}/{len(regions)} eudc_egr_rms_ratio={ratio:.3f} "
            f"(grade scale: gap_closed median={np.median(gap_grade):.3f}) "
            f"true cost tuned={np.round(tuned, 2).tolist()}"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--calibrator", default="balanced", choices=sorted(CALIBRATORS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--offset-free", action=argparse.BooleanOptionalAction, default=False)
    parser.add_argument("--aggregate", default="mean", choices=("mean", "worst", "quantile"))
    parser.add_argument("--polish-candidates", type=int, default=128)
    parser.add_argument("--polish-rounds", type=int, default=2)
    parser.add_argument("--entry-candidates", type=int, default=0)
    parser.add_argument("--fallback", action=argparse.BooleanOptionalAction, default=True)
    parser.add_argument(
        "--fallback-calm",
        default=",".join(str(c) for c in FALLBACK_CALM),
        help="comma-separated factors on R of the fallback's calm ladder ('' for none)",
    )
    parser.add_argument("--direct-initial-factor", type=int, default=4)
    parser.add_argument("--direct-restart-factor", type=int, default=2)
    parser.add_argument(
        "--regions", default="all", help="comma-separated region indices (default all 12)"
    )
    parser.add_argument(
        "--save", metavar="PATH", help="pickle the cost model, references and polished set here"
    )
    args = parser.parse_args()
    direct_budget = direct_preset(args.direct_initial_factor, args.direct_restart_factor)
    option = OffsetFree() if args.offset_free else None
    regions = list(default_regions().regions)
    if args.regions != "all":
        regions = [regions[int(i)] for i in args.regions.split(",")]
    cal = CALIBRATORS[args.calibrator]
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    F, grades = graded_candidates(regions, cal, rng, N_CLOSED_LOOP, N_SYNTHETIC)
    model = fit(F, grades, cal, rng, args.seed)
    print(f"cost model: {len(F)} grades on the design model, {time.perf_counter() - t0:.1f} s")

    references: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for plant in JUDGED:
        true = FeatureCost(plant=plant, cost=cal.hidden_cost, name=cal.name, offset_free=option)
        direct = tune_regions(
            regions, true, preset=direct_budget, seed=args.seed + 1, n_workers=args.workers
        )
        default = np.array([r.default_cost for r in direct.regions])
        best = np.array([r.cost for r in direct.regions])
        references[plant] = (default, best)
        print(
            f"direct on {plant} ({direct_budget.evaluations} evaluations/region, "
            f"{direct.wall_s:.0f} s): "
            f"default={np.round(default, 2).tolist()} best={np.round(best, 2).tolist()}"
        )

    robust = plant_set("robust")
    if args.aggregate != robust.aggregate:
        from dataclasses import replace

        robust = replace(robust, aggregate=args.aggregate)
    figures = {}
    for name, plants in (("design", None), ("robust-search", robust)):
        learned = LearnedCost(
            model=model, uncertainty_penalty=UNCERTAINTY_PENALTY, plants=plants, offset_free=option
        )
        run = tune_regions(regions, learned, preset=DEFAULT, seed=args.seed, n_workers=args.workers)
        print(f"{name}: tuned in {run.wall_s:.0f} s ({run.evaluations} evaluations)")
        weights = [r.weights for r in run.regions]
        figures[name] = judge(name, regions, weights, cal, option, references)
    # The product's default for a set with the engine stand-in: polish the search's result
    # there (mpctune.tuning.polish), as a tune job's assemble step does.
    target = target_plant(robust)
    assert target is not None
    t1 = time.perf_counter()
    with process_pool(args.workers) as pool:
        polished = polish_set(
            regions,
            learned,
            {int(r.index): w for r, w in zip(regions, weights, strict=True)},
            target=target,
            n=args.polish_candidates,
            rounds=args.polish_rounds,
            seed=args.seed,
            fallback=False,
            map_regions=pool.map,
            width=args.workers,
        )
    print(
        f"polish on {target.name}: {time.perf_counter() - t1:.0f} s, "
        f"{sum(len(r.checks) for r in polished.rounds)} drive cycles, "
        f"kept in regions {[r.kept for r in polished.rounds]} (by round)"
    )
    by_index = polished.weights
    if args.save:  # to study the fallback without repeating the searches
        import pickle

        with open(args.save, "wb") as f:
            pickle.dump({"model": model, "references": references, "polished": by_index}, f)
    if args.entry_candidates or args.fallback:
        weights = [by_index[int(r.index)] for r in regions]
        figures["robust-polish"] = judge("robust-polish", regions, weights, cal, option, references)
    if args.entry_candidates:
        t1 = time.perf_counter()
        with process_pool(args.workers) as pool:
            by_index, entries = repair_entries(
                regions, learned, by_index, target=target, n=args.entry_candidates,
                seed=args.seed, map_regions=pool.map,
            )  # fmt: skip
        print(
            f"entry repair on {target.name}: {time.perf_counter() - t1:.0f} s, repaired "
            f"{[e.region_index for e in entries if e.repaired]}, searched "
            f"{[e.region_index for e in entries if e.evaluations]}"
        )
        if args.fallback:
            weights = [by_index[int(r.index)] for r in regions]
            figures["robust-entry"] = judge(
                "robust-entry", regions, weights, cal, option, references
            )
    if args.fallback:
        t1 = time.perf_counter()
        calm = [float(c) for c in args.fallback_calm.split(",") if c.strip()]
        with process_pool(args.workers) as pool:
            by_index, checks = fall_back(
                regions, learned, by_index, target=target, calm=calm, map_cycles=pool.map
            )
        kept = [(c.region_index, c.power, c.calm) for c in checks if c.kept]
        print(
            f"fallback on {target.name} (calm ladder {calm}): {time.perf_counter() - t1:.0f} s, "
            f"{len(checks)} drive cycles, kept {kept} (region, power, calm)"
        )
    weights = [by_index[int(r.index)] for r in regions]
    figures["robust"] = judge("robust", regions, weights, cal, option, references)
    step_ratio = step_cpu_ratio(regions, weights, option)
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; offset_free={args.offset_free}")
    d, h = figures["robust"]["airpath4"], figures["robust"]["wahlstrom"]
    print(
        f"design-model figures of the robust set: regions_improved={d['improved']}/{d['n']} "
        f"gap_closed_median={d['gap_median']:.3f} chatter={d['chatter']}/{d['n']} "
        f"eudc_egr_rms_ratio={d['eudc_ratio']:.3f}"
    )
    print(
        f"transfer regions_improved_hifi={h['improved']}/{h['n']} "
        f"gap_closed_hifi_median={h['gap_median']:.3f} chatter_hifi={h['chatter']}/{h['n']} "
        f"eudc_egr_rms_ratio_hifi={h['eudc_ratio']:.3f} hifi_step_ratio={step_ratio:.2f}"
    )


if __name__ == "__main__":
    main()
