"""The units of work a job is made of, by name.

A task is a function ``(store, job_id, args, progress) -> dict`` run inside one DBOS step
of a task workflow (see :mod:`mpctune.jobs.workflows`); its JSON-able return value is the
step's recorded output. Modules are imported on first use, so a worker does not load torch
before it trains a model.
"""

from __future__ import annotations

import importlib
import logging
from collections.abc import Callable
from typing import Any

from mpctune.errors import InvalidInputError, MpctuneError
from mpctune.jobs.progress import ProgressReporter
from mpctune.store import Store

_log = logging.getLogger(__name__)
JSON = dict[str, Any]
TaskFunction = Callable[[Store, int, JSON, ProgressReporter], JSON]

# task name → "module:function" under mpctune.jobs
TASKS: dict[str, str] = {
    "generate": "generate:generate_task",
    "train": "train:train_task",
    "validate": "validate:validate_task",
    "tune_plan": "tune:plan_task",
    "tune_initial": "tune:initial_task",
    "tune_region": "tune:region_task",
    "tune_polish": "tune:polish_task",
    "tune_guard": "tune:guard_task",
    "tune_assemble": "tune:assemble_task",
    "campaign_propose": "campaign_round:propose_task",
    "refine_propose": "refine_propose:propose_task",
}


def resolve(task: str) -> TaskFunction:
    """The function of task ``task`` (InvalidInputError for an unknown name)."""
    try:
        module_name, function_name = TASKS[task].split(":")
    except KeyError:
        raise InvalidInputError(f"task: unknown task {task!r}") from None
    module = importlib.import_module(f"mpctune.jobs.{module_name}")
    function: TaskFunction = getattr(module, function_name)
    return function


def recorded_result(store: Store, job_id: int, task: str, args: JSON) -> JSON | None:
    """The result of a task whose output was stored by an earlier run, else None.

    A task runs again after a crash or a transient database error, possibly after its
    write committed. Most tasks write under unique keys, so running again is harmless; a
    training run registers a new model *version*, so a second run would add a second one:
    the job's model, if already registered, is its result.
    """
    if task != "train":
        return None
    name = args.get("cost_model_name")
    latest = store.cost_models.latest(str(name)) if name else None
    if latest is None or latest.provenance.get("job_id") != job_id:
        return None
    return {"cost_model_id": latest.id, "version": latest.version, "n_labels": latest.n_labels}


def run(store: Store, job_id: int, task: str, args: JSON, progress: ProgressReporter) -> JSON:
    """Run task ``task`` of job ``job_id`` with ``args``; returns its JSON result.

    Idempotent: a task whose result is already stored returns it (:func:`recorded_result`).
    """
    done = recorded_result(store, job_id, task, args)
    if done is not None:
        return done
    result = resolve(task)(store, job_id, args, progress)
    if task in RANKING_CHANGES:
        precompute_ranking(store)
    return result


# Tasks after which the active-learning ranking is out of date: a new cost model, a new pool.
RANKING_CHANGES = frozenset({"train", "generate"})


def precompute_ranking(store: Store) -> None:
    """Rank the pool for the latest model now, in the worker, so that the first
    ``/labelling/next`` after a train or generate job finds it ready instead of computing
    it on the request path (seconds). A failure leaves the request path to do it."""
    from mpctune import labelling

    try:
        labelling.ensure_ranking(store)
    except MpctuneError as exc:
        _log.warning("active-learning ranking not precomputed: %s", exc)
