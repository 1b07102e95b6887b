"""Benchmark: one EUDC drive-cycle run of a 12-region controller set.

A drive cycle is what a validation runs per plant, and what a tune job's drive-cycle guard
and fallback run once per candidate they try (over a hundred per tune job on a set with
the higher-fidelity plant: ``bench/tune_job.py``).  Timed: :func:`mpctune.sim.cycle_run`
on the design model and on the higher-fidelity plant, for the default weights and for
``--sets`` sets of random weights (``mpctune.mpc.random_weights``, seed 0), each run
``--repeats`` times (CPU time, ``time.process_time``; median over all runs of a plant).

Baseline, in the same run: the same call with the per-profile point tables (each distinct
operating point's active region and feedforward, which depend on the profile and not on the
weights) computed afresh for every run, as every run did before they were cached.  Both give
bit-for-bit the same result (checked).

Last line: ``cycle cpu_s_median=<cached> uncached_cpu_s_median=<baseline> speedup=<r>``
(the higher-fidelity plant).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from mpctune.mpc import Weights, random_weights
from mpctune.sim import cycle, cycle_run


def _timed(weights: dict[int, Weights], plant: str, cached: bool) -> tuple[float, bytes]:
    if not cached:
        cycle._POINT_TABLES.clear()
    t0 = time.process_time()
    run = cycle_run(weights, plant=plant)
    return time.process_time() - t0, run.y.tobytes() + run.u.tobytes()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--sets", type=int, default=3)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    sets = [dict.fromkeys(range(12), Weights.default())]
    sets += [{i: random_weights(rng) for i in range(12)} for _ in range(args.sets)]
    cycle_run(sets[0], plant="wahlstrom")  # compile and warm both paths
    medians = {}
    wall = time.perf_counter()
    for plant in ("airpath4", "wahlstrom"):
        times: dict[bool, list[float]] = {True: [], False: []}
        for weights in sets:
            for _ in range(args.repeats):
                outputs = {}
                for cached in (False, True):  # interleaved, so that load hits both alike
                    t, outputs[cached] = _timed(weights, plant, cached)
                    times[cached].append(t)
                assert outputs[True] == outputs[False], "the cache changed a result"
        medians[plant] = (float(np.median(times[True])), float(np.median(times[False])))
        print(
            f"{plant}: {len(times[True])} runs, CPU median {medians[plant][0]:.3f} s cached, "
            f"{medians[plant][1]:.3f} s computing the point tables every run"
        )
    load = os.getloadavg()
    print(f"wall {time.perf_counter() - wall:.0f} s; load average {load[0]:.2f} {load[1]:.2f}")
    cached_s, uncached_s = medians["wahlstrom"]
    print(
        f"cycle cpu_s_median={cached_s:.3f} uncached_cpu_s_median={uncached_s:.3f} "
        f"speedup={uncached_s / cached_s:.2f}"
    )


if __name__ == "__main__":
    main()
