"""Tuning several regions in parallel over processes.

:func:`tune_regions` fans out in two rounds over a :class:`ProcessPoolExecutor` (2 workers by
default): every region's initial batch (:func:`~mpctune.tuning.region.plan_region`), then
every (region, restart) pair (:func:`~mpctune.tuning.region.run_restart`), so restarts of a
slow region do not wait behind each other.  Results are identical to running
:func:`~mpctune.tuning.region.tune_region` per region in one process: streams derive from
(seed, region, step), never from scheduling.  Progress from the workers travels over a
manager queue and is reported in the caller's process.
"""

from __future__ import annotations

import multiprocessing
import os
import queue
import sys
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights
from mpctune.tuning.objectives import ObjectiveProvenance, RegionObjective
from mpctune.tuning.presets import Preset, get_preset
from mpctune.tuning.region import (
    ProgressCallback,
    RegionPlan,
    RegionTuning,
    RestartResult,
    assemble_region,
    plan_region,
    run_restart,
)

DEFAULT_WORKERS = 2


@dataclass(frozen=True)
class TuningRun:
    """Tuned weights of several regions.

    Attributes
    ----------
    regions : tuple of RegionTuning
        In the order the regions were given.
    preset : Preset
        Settings used.
    seed : int
        Root seed.
    provenance : ObjectiveProvenance
        The objective (cost model id/version, plant, feature set).
    wall_s : float
        Wall time of the whole run [s] (not part of equality).
    """

    regions: tuple[RegionTuning, ...]
    preset: Preset
    seed: int
    provenance: ObjectiveProvenance
    wall_s: float = field(default=0.0, compare=False)

    @property
    def evaluations(self) -> int:
        """Total objective evaluations."""
        return sum(r.evaluations for r in self.regions)

    @property
    def weights_by_region(self) -> dict[int, Weights]:
        """Region index → tuned weights."""
        return {r.region_index: r.weights for r in self.regions}


class _QueueProgress:
    """Picklable progress callback that forwards events to the parent over a queue."""

    def __init__(self, events: Any) -> None:
        self.events = events

    def __call__(self, region_index: int, iteration: int, best: float) -> None:
        self.events.put((region_index, iteration, best))


class _ProgressRelay:
    """Drains worker events in a thread, reporting the best cost per region so far."""

    def __init__(self, events: Any, progress: ProgressCallback) -> None:
        self.events, self.progress = events, progress
        self.best: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> _ProgressRelay:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self._drain(block=False)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._drain(block=True)

    def _drain(self, *, block: bool) -> None:
        while True:
            try:
                region, iteration, best = self.events.get(block=block, timeout=0.05)
            except (queue.Empty, EOFError, OSError):
                return
            self.best[region] = min(best, self.best.get(region, float("inf")))
            self.progress(region, iteration, self.best[region])


def _limit_threads() -> None:
    """Worker initialiser: one BLAS/torch thread per process (the pool is the parallelism)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def tune_regions(
    regions: Sequence[Any],
    objective: RegionObjective,
    *,
    preset: str | Preset = "default",
    seed: int,
    progress: ProgressCallback | None = None,
    n_workers: int = DEFAULT_WORKERS,
    executor: Executor | None = None,
    **overrides: Any,
) -> TuningRun:
    """Tune every region, fanning out over processes per region and per restart.

    Parameters
    ----------
    regions : sequence of Region
        Regions to tune (e.g. ``default_regions().regions``); indices must be distinct.
    objective : RegionObjective
        Batch objective; must be picklable when ``n_workers > 1``.
    preset : str or Preset
        Settings; ``overrides`` change fields (e.g. ``n_initial``, ``iterations``).
    seed : int
        Root seed; a region's result depends only on it, its index, the preset and the
        objective.
    progress : callable, optional
        ``(region index, iteration, best cost)``, called in this process.
    n_workers : int
        Worker processes (1: run here, no pool).
    executor : concurrent.futures.Executor, optional
        Use this executor instead of creating a pool (it is not shut down); ``progress``
        is then handed to the tasks as is, so it must be picklable for a process pool.

    Returns
    -------
    TuningRun
    """
    indices = [int(r.index) for r in regions]
    if len(set(indices)) != len(indices):
        raise InvalidInputError(f"duplicate regions in {indices}")
    p = get_preset(preset, **overrides)
    t0 = time.perf_counter()
    if executor is None and n_workers <= 1:
        plans, restarts = _run_rounds(_InlineExecutor(), regions, objective, p, seed, progress)
    elif executor is not None:
        plans, restarts = _run_rounds(executor, regions, objective, p, seed, progress)
    else:
        plans, restarts = _run_in_pool(regions, objective, p, seed, progress, n_workers)
    results = tuple(
        assemble_region(region, plan, restarts[plan.region_index], objective.provenance)
        for region, plan in zip(regions, plans, strict=True)
    )
    return TuningRun(results, p, seed, objective.provenance, wall_s=time.perf_counter() - t0)


def process_pool(n_workers: int) -> ProcessPoolExecutor:
    """A pool for tuning work: spawned workers (a forked one can inherit a held OpenMP or
    torch lock from the caller and hang) limited to one thread each."""
    context = multiprocessing.get_context("spawn")
    return ProcessPoolExecutor(n_workers, mp_context=context, initializer=_limit_threads)


def _run_in_pool(
    regions: Sequence[Any],
    objective: RegionObjective,
    preset: Preset,
    seed: int,
    progress: ProgressCallback | None,
    n_workers: int,
) -> tuple[list[RegionPlan], dict[int, list[RestartResult]]]:
    context = multiprocessing.get_context("spawn")
    with process_pool(n_workers) as pool:
        if progress is None:
            return _run_rounds(pool, regions, objective, preset, seed, None)
        with context.Manager() as manager:
            events = manager.Queue()
            with _ProgressRelay(events, progress):
                return _run_rounds(pool, regions, objective, preset, seed, _QueueProgress(events))


def _run_rounds(
    executor: Executor,
    regions: Sequence[Any],
    objective: RegionObjective,
    preset: Preset,
    seed: int,
    progress: ProgressCallback | None,
) -> tuple[list[RegionPlan], dict[int, list[RestartResult]]]:
    plan_futures = [
        executor.submit(plan_region, r, objective, preset=preset, seed=seed) for r in regions
    ]
    plans = [f.result() for f in plan_futures]
    if progress is not None:
        for plan in plans:
            progress(plan.region_index, 0, min(s.cost for s in plan.starts))
    futures: list[Future[RestartResult]] = [
        executor.submit(run_restart, region, objective, plan, k, progress=progress)
        for region, plan in zip(regions, plans, strict=True)
        for k in range(len(plan.starts))
    ]
    restarts: dict[int, list[RestartResult]] = {plan.region_index: [] for plan in plans}
    for f in futures:
        result = f.result()
        restarts[result.region_index].append(result)
    return plans, restarts


class _InlineExecutor(Executor):
    """Runs submitted calls immediately in this process (``n_workers=1``)."""

    def submit(self, fn: Any, /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # re-raised by .result(), as a pool would
            future.set_exception(exc)
        return future
