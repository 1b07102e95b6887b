"""Benchmark: a tune job's polish on the engine stand-in, spread over the workers.

A tune job on the ``robust`` plant set (12 regions; a small search, ``--n-initial`` and
``--iterations``; the polish at its defaults, 128 candidates in 2 rounds) runs on two worker
processes (``python -m mpctune.jobs``) on a fresh SQLite database.  Its cost model is trained
on a simulated calibrator's grades as in ``bench/transfer.py`` (120 closed-loop and 60
synthetic responses).  The polish runs as tasks: per round one ``tune_polish`` per region,
spread over the workers, then one ``tune_guard`` (the drive-cycle checks, a region's
candidates side by side on the machine's cores).

Measured:

- ``polish_wall_s``: the job's polish phase, from the progress message of its last restart
  (when the polish tasks are queued) to the assemble's first (polled every 0.1 s);
- ``sequential_wall_s``: :func:`mpctune.tuning.polish_set` without the fallback on the same
  search results in one process, which is what the assemble task ran before the polish
  became tasks (the fallback still runs in the assemble, so both leave it out);
- ``pool_wall_s``: the strongest baseline, the same ``polish_set`` on a pool of as many
  processes as workers (regions side by side, and a region's drive-cycle checks side by
  side), with no job engine in between.

All three give the same weights (checked).  ``speedup`` is sequential over tasks.

Wall times, because the gain is the second core; the load average is printed beside them.
Last line: ``tune_job polish_wall_s=<tasks> sequential_wall_s=<one process>
pool_wall_s=<pool> speedup=<r>``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mpctune.expert import CALIBRATORS
from mpctune.features import EXTENDED
from mpctune.jobs.params import TuneParams
from mpctune.jobs.service import submit_job
from mpctune.jobs.tune import objective_for
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.store import JobStatus, open_store
from mpctune.tuning import polish_set, target_plant
from mpctune.tuning.parallel import process_pool

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tuning import fit, graded_candidates  # the sibling benchmark's helpers

N_CLOSED_LOOP, N_SYNTHETIC = 120, 60


def _workers(database_url: str, n: int, log_dir: Path) -> list[subprocess.Popen[bytes]]:
    env = dict(os.environ, MPCTUNE_DATABASE_URL=database_url)
    env.pop("MPCTUNE_DBOS_SYSTEM_DATABASE_URL", None)
    return [
        subprocess.Popen(
            [sys.executable, "-m", "mpctune.jobs", "--executor-id", f"bench-{k}"],
            env=env,
            stdout=(log_dir / f"worker-{k}.log").open("wb"),
            stderr=subprocess.STDOUT,
        )
        for k in range(n)
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-initial", type=int, default=4)
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    cal = CALIBRATORS["balanced"]
    regions = default_regions().regions
    rng = np.random.default_rng(args.seed)
    F, grades = graded_candidates(regions, cal, rng, N_CLOSED_LOOP, N_SYNTHETIC)
    model = fit(F, grades, cal, rng, args.seed)

    workspace = Path(tempfile.mkdtemp(prefix="mpctune-bench-tune-job-"))
    database_url = f"sqlite:///{workspace / 'bench.db'}"
    store = open_store(database_url)
    record = store.cost_models.add(
        "bench", model.to_bytes(), metrics={}, feature_set=EXTENDED.name,
        provenance={"source": "bench/tune_job.py"}, n_labels=len(grades),
    )  # fmt: skip
    params = {"cost_model_id": record.id, "plant_set": "robust", "n_initial": args.n_initial,
              "iterations": args.iterations, "n_restarts": 1, "seed": args.seed}  # fmt: skip
    procs = _workers(database_url, args.workers, workspace)
    try:
        job = submit_job(store, kind="tune", params=params, submitted_by=None)
        polish_start = polish_end = None
        message, changed = job.message, time.perf_counter()
        while not job.status.is_terminal:
            time.sleep(0.1)
            job = store.jobs.get(job.id)
            now = time.perf_counter()
            polishing = "polish round" in (job.message or "")
            if polishing and polish_start is None:
                polish_start = changed  # the last restart's message: the polish was queued
            if polish_start is not None and polish_end is None and not polishing:
                polish_end = now
            if job.message != message:
                message, changed = job.message, now
    finally:
        for proc in procs:
            proc.kill()
            proc.wait(timeout=30)
    if job.status is not JobStatus.SUCCEEDED or polish_start is None or polish_end is None:
        raise SystemExit(f"tune job did not polish and succeed: {job.status}, {job.error}")
    load_tasks = os.getloadavg()[0]
    tasks_wall = polish_end - polish_start

    tune = TuneParams.model_validate({k: v for k, v in params.items() if k != "cost_model_id"})
    plants = tune.resolved_plant_set()
    target = target_plant(plants)
    assert plants is not None and target is not None
    searched = {
        row.region: Weights.from_dict(row.payload["result"]["weights"])
        for row in store.region_results.list(job.id)
    }
    objective = objective_for(store, record.id, plants=plants)
    options = {"target": target, "n": tune.polish_candidates, "rounds": tune.polish_rounds,
               "seed": args.seed, "fallback": False}  # fmt: skip
    wall, cpu = time.perf_counter(), time.process_time()
    expected = polish_set(regions, objective, searched, **options)
    sequential_wall, sequential_cpu = time.perf_counter() - wall, time.process_time() - cpu
    load_sequential = os.getloadavg()[0]
    wall = time.perf_counter()
    with process_pool(args.workers) as pool:
        pooled = polish_set(
            regions, objective, searched, map_regions=pool.map, width=args.workers, **options
        )
    pool_wall = time.perf_counter() - wall
    assert pooled.weights == expected.weights
    assert job.result is not None
    controller = store.controller_sets.get(int(job.result["controller_set_id"]))
    polished = controller.provenance["polish"]
    kept_by_rounds = sorted({i for r in polished["rounds"] for i in r["kept"]})
    assert kept_by_rounds == expected.kept, (kept_by_rounds, expected.kept)
    for i in sorted(set(expected.kept) - set(polished["fell_back"])):
        assert Weights.from_dict(controller.regions[i]) == expected.weights[i], i
    store.close()

    print(f"job: {len(searched)} regions, polish {tune.polish_candidates} candidates × "
          f"{tune.polish_rounds} rounds on {target.name} in a set of {len(plants.plants)} "
          f"plants; regions polished {expected.kept}")  # fmt: skip
    print(f"polish as tasks on {args.workers} workers: wall {tasks_wall:.1f} s "
          f"(load average {load_tasks:.2f})")  # fmt: skip
    print(f"polish_set in one process: wall {sequential_wall:.1f} s, CPU {sequential_cpu:.1f} s "
          f"(load average {load_sequential:.2f})")  # fmt: skip
    print(f"polish_set on a pool of {args.workers} processes: wall {pool_wall:.1f} s "
          f"(load average {os.getloadavg()[0]:.2f}); the tasks take "
          f"{tasks_wall / pool_wall:.2f}x its wall time")  # fmt: skip
    print(f"tune_job polish_wall_s={tasks_wall:.1f} sequential_wall_s={sequential_wall:.1f} "
          f"pool_wall_s={pool_wall:.1f} speedup={sequential_wall / tasks_wall:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
