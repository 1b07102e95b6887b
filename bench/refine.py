"""Benchmark: refine the robustly tuned set on a (simulated) test bench, run by run, over REST.

1. **Offline** (as ``bench/transfer.py``): a simulated calibrator grades as many design-model
   responses as the demo (120 closed-loop, 60 synthetic, noisy grades), a cost model is trained
   on them, and every region is tuned on the ``robust`` plant set (``default`` preset).  Cached
   in ``--cache`` (the offline part takes most of the time and does not change between runs).
2. **The bench**: ``mpctune bench-client`` as a separate process on the higher-fidelity plant
   with sensor noise (0.5 kPa, 0.003 EGR rate at 100 Hz) and optionally a
   ``--parameter-offset`` of its uncertain parameters from the twin's (default 0).
3. **The session**: a local ``mpctune serve`` (SQLite, one worker) holding the cost model and
   the offline set; ``POST /refinements`` (``runs_per_region``, evidence ``compare``); the same
   calibrator (its noise as usual) answers what the Compare page serves — each candidate's
   bench run against the incumbent's — through ``/labelling/pair`` and ``POST /comparisons``.
4. **Judged** by the calibrator's *true* cost on the bench plant without sensor noise: the
   refined set against the offline set, and against the better of the offline set and the
   best found by optimising the true cost directly on the bench plant (``default`` preset,
   4× the initial points, 2× the restarts; cached too) — a region where the direct search
   found nothing better than the offline set has no gap and is left out of the median.
   ``unsafe_runs``: runs handed to the bench whose response, re-simulated on the bench plant
   without noise, chatters or fails.

Last line:
``refine runs_per_region=<n> bench_grades=<m> regions_improved_bench=<k>/12
gap_closed_bench_median=<x> unsafe_runs=<u>`` (``bench_grades``: every answer the calibrator
gave on bench runs, comparisons included).
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from mpctune.demo.campaign import compare_next
from mpctune.demo.client import ServiceClient
from mpctune.demo.server import LocalService
from mpctune.expert import CALIBRATORS
from mpctune.jobs.controllers import region_entry
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.plant.plantset import plant_set
from mpctune.refine import BenchPlant
from mpctune.sim import step_response
from mpctune.store import open_store
from mpctune.tuning import DEFAULT, FeatureCost, LearnedCost, tune_regions

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from transfer import N_CLOSED_LOOP, N_SYNTHETIC, UNCERTAINTY_PENALTY, direct_preset
from tuning import fit, graded_candidates  # the sibling benchmarks' helpers

NOISE = (500.0, 0.003)
#: The bench scenario: the spec's (the start held open-loop at the design model's inputs;
#: holding it with the tuned MPC first leaves that MPC's steady offset, larger here).
HOLD_S = 0.0
SESSION_TIMEOUT_S = 7200.0


def offline(args: argparse.Namespace, cal: Any, regions: list[Any]) -> dict[str, Any]:
    """The cost model and the robustly tuned set (from the cache when it holds them)."""
    path = Path(args.cache)
    if path.exists():
        data: dict[str, Any] = json.loads(path.read_text())
        if data.get("seed") == args.seed and data.get("calibrator") == cal.name:
            print(f"offline set and model from {path}")
            return data
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    F, grades = graded_candidates(regions, cal, rng, N_CLOSED_LOOP, N_SYNTHETIC)
    model = fit(F, grades, cal, rng, args.seed)
    learned = LearnedCost(
        model=model, uncertainty_penalty=UNCERTAINTY_PENALTY, plants=plant_set("robust")
    )
    run = tune_regions(regions, learned, preset=DEFAULT, seed=args.seed, n_workers=args.workers)
    print(f"offline: model and robust tune in {time.perf_counter() - t0:.0f} s")
    data = {
        "seed": args.seed,
        "calibrator": cal.name,
        "model": base64.b64encode(model.to_bytes()).decode(),
        "metrics": {k: m.to_dict() for k, m in model.metrics.items()},
        "weights": {str(r.region_index): r.weights.to_dict() for r in run.regions},
    }
    path.write_text(json.dumps(data))
    return data


def direct_reference(
    args: argparse.Namespace, cal: Any, regions: list[Any], bench: BenchPlant
) -> np.ndarray:
    """The best true cost per region found by optimising it directly on the bench plant."""
    path = Path(args.cache).with_suffix(".direct.json")
    key = f"{cal.name}:{args.seed}:{args.parameter_offset}:hold{HOLD_S}"
    if path.exists() and json.loads(path.read_text()).get("key") == key:
        return np.array(json.loads(path.read_text())["best"])
    true = FeatureCost(
        plant=bench.spec(), cost=cal.hidden_cost, name=cal.name, precondition_s=HOLD_S
    )
    preset = direct_preset(4, 2)
    run = tune_regions(regions, true, preset=preset, seed=args.seed + 1, n_workers=args.workers)
    best = np.array([r.cost for r in run.regions])
    print(
        f"direct on the bench plant ({preset.evaluations} evaluations/region, {run.wall_s:.0f} s)"
    )
    path.write_text(json.dumps({"key": key, "best": best.tolist()}))
    return best


def seed_service(url: str, data: dict[str, Any], regions: list[Any]) -> tuple[int, str, str]:
    """Store the cost model and the offline set; the set's id and two tokens."""
    store = open_store(url)
    try:
        model = store.cost_models.add(
            "offline",
            base64.b64decode(data["model"]),
            metrics=data["metrics"],
            feature_set="extended",
            provenance={"source": "bench/refine.py"},
            n_labels=180,
        )
        entries = [
            region_entry(
                int(r.index),
                r.theta,
                Weights.from_dict(data["weights"][str(r.index)]),
                score_default=None,
                score_tuned=None,
            )
            for r in regions
        ]
        cset = store.controller_sets.add(
            regions=entries,
            provenance={"source": "bench/refine.py", "plant_set": "robust"},
            cost_model_id=model.id,
        )
        _, engineer = store.users.create("bench-engineer", "engineer")
        _, calibrator = store.users.create("bench-calibrator", "calibrator")
        return cset.id, engineer, calibrator
    finally:
        store.close()


def answer(grader: ServiceClient, cal: Any, stop: threading.Event, answers: list[int]) -> None:
    """The calibrator answers what the Compare page serves (bench pairs come first)."""
    rng = np.random.default_rng(11)
    while not stop.is_set():
        try:
            if compare_next(grader, cal, rng):
                answers.append(1)
                continue
        except Exception as exc:  # a transient HTTP error: try again
            print(f"calibrator: {exc}")
        stop.wait(0.5)


def judge(cal: Any, regions: list[Any], bench: BenchPlant, weights: list[Weights]) -> np.ndarray:
    """True cost of each region's weights on the bench plant (no sensor noise)."""
    true = FeatureCost(
        plant=bench.spec(), cost=cal.hidden_cost, name=cal.name, precondition_s=HOLD_S
    )
    return np.array([true(r, [w])[0] for r, w in zip(regions, weights, strict=True)])


def unsafe(bench: BenchPlant, runs: list[dict[str, Any]]) -> int:
    """Runs whose response on the bench plant (no noise) chatters or fails."""
    regions = default_regions().regions
    bad = 0
    for run in runs:
        resp = step_response(
            regions[int(run["region"])],
            Weights.from_dict(run["controller"]),
            plant=bench.spec(),
            precondition_s=HOLD_S,
        )
        f = resp.features.failure
        bad += f is not None and (f.unacceptable or any(f.chattering))
    return bad


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--calibrator", default="balanced", choices=sorted(CALIBRATORS))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--runs-per-region", type=int, default=6)
    parser.add_argument("--trust-factor", type=float, default=3.0)
    # The bench: the higher-fidelity plant with sensor noise.  An offset of its
    # parameters from the twin's is optional: at 3 % the offline set's responses there lie
    # far outside anything graded (true costs 21-550), at 5 % some starts lie beyond the
    # reference and their logs are refused.
    parser.add_argument("--parameter-offset", type=float, default=0.0)
    parser.add_argument("--cache", default=str(Path(tempfile.gettempdir()) / "mpctune-refine.json"))
    args = parser.parse_args()
    cal = CALIBRATORS[args.calibrator]
    regions = list(default_regions().regions)
    bench = BenchPlant(noise_std=NOISE, parameter_offset=args.parameter_offset, seed=args.seed)
    data = offline(args, cal, regions)
    best = direct_reference(args, cal, regions, bench)
    offline_w = [Weights.from_dict(data["weights"][str(r.index)]) for r in regions]

    workspace = Path(tempfile.mkdtemp(prefix="mpctune-refine-"))
    url = f"sqlite:///{workspace / 'mpctune.db'}"
    set_id, engineer_token, calibrator_token = seed_service(url, data, regions)
    t0 = time.perf_counter()
    with LocalService(workspace, workers=1, database_url=url) as svc:
        engineer = ServiceClient(svc.base_url, engineer_token)
        grader = ServiceClient(svc.base_url, calibrator_token)
        params = {
            "controller_set_id": set_id,
            "runs_per_region": args.runs_per_region,
            "trust_factor": args.trust_factor,
            "bench": "benchsim",
            "seed": args.seed,
        }
        session = engineer.post("/refinements", {"params": params})
        job_id = int(session["job"]["id"])
        argv = [
            sys.executable,
            "-m",
            "mpctune.cli",
            "bench-client",
            "--url",
            svc.base_url,
            "--token",
            engineer_token,
            "--session",
            str(job_id),
            "--bench",
            "benchsim",
            "--noise-p-kpa",
            str(NOISE[0] / 1e3),
            "--noise-egr",
            str(NOISE[1]),
            "--parameter-offset",
            str(args.parameter_offset),
            "--seed",
            str(args.seed),
            "--poll-s",
            "0.5",
        ]
        log = (workspace / "bench-client.log").open("wb")
        client = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT)
        stop, answers = threading.Event(), list[int]()
        thread = threading.Thread(target=answer, args=(grader, cal, stop, answers), daemon=True)
        thread.start()
        last = ""
        deadline = time.monotonic() + SESSION_TIMEOUT_S
        while True:
            status = engineer.get(f"/refinements/{job_id}")
            job = status["job"]
            if job["status"] not in ("queued", "running"):
                break
            if job["message"] != last:
                print(f"[{time.perf_counter() - t0:6.0f} s] {job['message']}", flush=True)
                last = job["message"]
            if time.monotonic() > deadline:
                raise SystemExit(f"session {job_id} did not finish: {status}")
            time.sleep(2.0)
        stop.set()
        thread.join(timeout=30)
        client.wait(timeout=120)
        log.close()
        runs = engineer.get(f"/refinements/{job_id}/runs")
        if job["status"] != "succeeded":
            raise SystemExit(f"session {job_id} {job['status']}: {job['error']}")
        refined_set = engineer.get(f"/controllers/{status['result_controller_set_id']}")
    wall = time.perf_counter() - t0
    refined_w = [
        Weights.from_dict(e) for e in sorted(refined_set["regions"], key=lambda e: e["region"])
    ]
    before = judge(cal, regions, bench, offline_w)
    after = judge(cal, regions, bench, refined_w)
    # The remaining gap is to the better of the direct optimum and the offline set itself (a
    # direct search started from the offline set would do no worse); a region where the
    # direct search found nothing better has no gap to close and is left out of the median.
    reference = np.minimum(best, before)
    has_gap = before - reference > 1e-9
    gap = np.where(has_gap, (before - after) / np.where(has_gap, before - reference, 1.0), np.nan)
    improved = int(np.sum(after < before - 1e-9))
    per_region = [sum(1 for r in runs if int(r["region"]) == int(g.index)) for g in regions]
    n_unsafe = unsafe(bench, runs)
    load = os.getloadavg()
    print(f"session {job_id}: {len(runs)} runs in {wall:.0f} s wall; stop: {status['stop_reason']}")
    print(f"true cost on the bench plant: offline={np.round(before, 2).tolist()}")
    print(f"                              refined={np.round(after, 2).tolist()}")
    print(f"                              direct best={np.round(best, 2).tolist()}")
    print(
        f"gap closed per region: {np.round(gap, 2).tolist()} (nan: no gap, the direct search "
        f"found nothing better than the offline set: {int(np.sum(~has_gap))} region(s)); "
        f"runs per region: {per_region}"
    )
    print(f"answers: {status['bench_grades']} grades, {status['bench_comparisons']} comparisons")
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(
        f"refine runs_per_region={max(per_region)} "
        f"bench_grades={status['bench_grades'] + status['bench_comparisons']} "
        f"regions_improved_bench={improved}/{len(regions)} "
        f"gap_closed_bench_median={float(np.nanmedian(gap)):.3f} unsafe_runs={n_unsafe}"
    )


if __name__ == "__main__":
    main()
