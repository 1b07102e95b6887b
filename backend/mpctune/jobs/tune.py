"""The ``tune`` job's tasks: plan, initial batch per region, one optimisation per restart,
assemble.

- ``tune_plan`` resolves the cost model (the latest when none is given) and lists the
  regions and the (region, restart) units;
- ``tune_initial`` (one durable task per region) scores the region's initial batch and
  chooses its starts (:func:`mpctune.tuning.region.plan_region`, seeded by (seed, region));
  its result, the region's plan, is recorded by DBOS, so a crash never scores it twice;
- ``tune_region`` (one durable task per unit, run by any worker) optimises from the plan's
  start number ``restart`` (:func:`~mpctune.tuning.region.run_restart`) and writes the
  outcome with ``store.region_results.put`` under the unique key (job, region, restart): a
  task re-run after a crash finds its row and cannot duplicate it;
- on a plant set with an engine stand-in, the polish there (:mod:`mpctune.tuning.polish`)
  runs in rounds: ``tune_polish`` (one task per region; in round 0 about the region's best
  restart, after that about the last round's result) and then ``tune_guard`` (the drive-cycle
  check of the round's polishes over the whole set), as
  :func:`~mpctune.tuning.polish.polish_set` does in one process;
- ``tune_assemble`` keeps the best restart per region
  (:func:`~mpctune.tuning.region.assemble_region`), takes the last polish round's set and
  applies the fallback toward the default weights, simulates the default and tuned step
  responses for the controller page and stores the controller set (one per job).
"""

from __future__ import annotations

import contextlib
import math
import os
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from mpctune.errors import InvalidInputError
from mpctune.jobs.controllers import region_entry
from mpctune.jobs.params import DEPRECATED_NAMES, TuneParams
from mpctune.jobs.progress import ProgressReporter
from mpctune.mpc import OffsetFree, Weights
from mpctune.plant.plantset import PlantSet, PlantSpec
from mpctune.store import Store
from mpctune.store.records import RegionResultRecord
from mpctune.tuning import Preset, get_preset
from mpctune.tuning.objectives import LearnedCost, ObjectiveProvenance
from mpctune.tuning.parallel import process_pool
from mpctune.tuning.polish import (
    FallbackCheck,
    Polish,
    PolishedSet,
    PolishRound,
    fall_back,
    guard_round,
    polish_region,
    target_plant,
)
from mpctune.tuning.region import (
    RegionPlan,
    RegionTuning,
    RestartResult,
    Start,
    assemble_region,
    plan_region,
    run_restart,
)

JSON = dict[str, Any]
PLANT = "airpath4"


def _num(x: float) -> float | None:
    """JSON has no infinity (PostgreSQL rejects it): non-finite costs are stored as null."""
    return float(x) if math.isfinite(x) else None


def _unnum(x: float | None) -> float:
    return math.inf if x is None else float(x)


def _start_json(s: Start) -> JSON:
    return {"restart": s.restart, "weights": s.weights.to_dict(), "cost": _num(s.cost)}


def _start_from(d: JSON) -> Start:
    return Start(int(d["restart"]), Weights.from_dict(d["weights"]), _unnum(d["cost"]))


def plan_json(plan: RegionPlan) -> JSON:
    """JSON form of a region's plan (its preset is rebuilt from the job's parameters)."""
    return {
        "region_index": plan.region_index,
        "seed": plan.seed,
        "initial_costs": [_num(c) for c in plan.initial_costs],
        "default_cost": _num(plan.default_cost),
        "starts": [_start_json(s) for s in plan.starts],
        "evaluations": plan.evaluations,
    }


def plan_from(d: JSON, preset: Preset) -> RegionPlan:
    """Inverse of :func:`plan_json`."""
    return RegionPlan(
        region_index=int(d["region_index"]),
        preset=preset,
        seed=int(d["seed"]),
        initial_costs=tuple(_unnum(c) for c in d["initial_costs"]),
        default_cost=_unnum(d["default_cost"]),
        starts=tuple(_start_from(s) for s in d["starts"]),
        evaluations=int(d["evaluations"]),
    )


def restart_json(r: RestartResult) -> JSON:
    """JSON form of one restart's outcome."""
    return {
        "region_index": r.region_index,
        "restart": r.restart,
        "method": r.method,
        "start": _start_json(r.start),
        "weights": r.weights.to_dict(),
        "cost": _num(r.cost),
        "history": [_num(c) for c in r.history],
        "evaluations": r.evaluations,
    }


def restart_from(d: JSON) -> RestartResult:
    """Inverse of :func:`restart_json`."""
    return RestartResult(
        region_index=int(d["region_index"]),
        restart=int(d["restart"]),
        method=str(d["method"]),
        start=_start_from(d["start"]),
        weights=Weights.from_dict(d["weights"]),
        cost=_unnum(d["cost"]),
        history=tuple(_unnum(c) for c in d["history"]),
        evaluations=int(d["evaluations"]),
    )


def preset_of(params: TuneParams) -> Preset:
    """The tuner preset with the job's budget (initial points, iterations, restarts)."""
    return get_preset(
        params.preset,
        n_initial=params.n_initial,
        iterations=params.iterations,
        n_restarts=params.n_restarts,
    )


def controller_option(params: TuneParams) -> OffsetFree | None:
    """The controller the job tunes: offset-free (default observer gain) or the paper's."""
    return OffsetFree() if params.uses_offset_free() else None


def objective_for(
    store: Store,
    cost_model_id: int,
    *,
    plants: PlantSet | None = None,
    offset_free: OffsetFree | None = None,
) -> LearnedCost:
    """The learned cost Ĉ_h of stored cost model ``cost_model_id``.

    Scored on the design plant, or combined over ``plants``; with the offset-free
    controller when ``offset_free`` is given.
    """
    from mpctune.costmodel import CostModel
    from mpctune.features import feature_set_by_name

    record = store.cost_models.get(cost_model_id)
    model = CostModel.from_bytes(record.artifact)
    feature_set = feature_set_by_name(model.feature_set.name, int(model.feature_set.version))
    return LearnedCost(
        plant=PLANT,
        plants=plants,
        offset_free=offset_free,
        feature_set=feature_set,
        model=model,
        model_id=str(record.id),
        model_version=str(record.version),
    )


def _objective(store: Store, params: TuneParams) -> LearnedCost:
    assert params.cost_model_id is not None  # resolved by plan_task
    return objective_for(
        store,
        params.cost_model_id,
        plants=params.resolved_plant_set(),
        offset_free=controller_option(params),
    )


def _params(args: JSON) -> TuneParams:
    """The job's parameters from a task's arguments (which carry extra keys; a plan made
    before the budget's renaming carries the deprecated names)."""
    known = {k: v for k, v in args.items() if k in TuneParams.model_fields}
    known.update(
        (old, v) for old, v in args.items() if DEPRECATED_NAMES.get(old, "") not in ("", *args)
    )
    return TuneParams.model_validate(known)


def _region(index: int) -> Any:
    from mpctune.plant import default_regions

    return default_regions().regions[index]


def plan_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Resolve the cost model and list the units; returns the parameters plus ``units``."""
    params = TuneParams.model_validate(args)
    cost_model_id = params.cost_model_id or store.cost_models.latest_id()
    if cost_model_id is None:
        raise InvalidInputError("cost_model_id: no cost model is stored yet; train one first")
    store.cost_models.get(cost_model_id)  # NotFoundError now rather than in every unit
    resolved = params.model_copy(update={"cost_model_id": cost_model_id})
    regions = resolved.region_indices()
    units = [[r, k] for r in regions for k in range(resolved.n_restarts)]
    # "restarts": the plan's own key, read by workflows.tune_workflow (plans stored before
    # the budget's renaming have it too); _params ignores it beside n_restarts.
    plan = resolved.model_dump(mode="json")
    return {
        **plan,
        "regions": regions,
        "units": units,
        "restarts": resolved.n_restarts,
        "polish_rounds_run": polish_rounds(resolved),
    }


def initial_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Score one region's initial batch; returns ``{"region", "plan"}`` (the plan as JSON)."""
    region_index = int(args["region"])
    params = _params(args)
    objective = _objective(store, params)
    plan = plan_region(_region(region_index), objective, preset=preset_of(params), seed=params.seed)
    return {"region": region_index, "plan": plan_json(plan)}


def region_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Optimise one (region, restart) from the region's plan and store its result once."""
    region_index, restart = int(args["region"]), int(args["restart"])
    params = _params(args)
    objective = _objective(store, params)
    preset = preset_of(params)
    region = _region(region_index)
    plan = plan_from(args["plan"], preset)
    if plan.region_index != region_index:
        raise InvalidInputError(f"plan: is region {plan.region_index}'s, not {region_index}'s")
    total = max(1, preset.iterations * preset.n_restarts)

    def on_iteration(_region: int, iteration: int, best: float) -> None:
        progress(iteration / total, f"region {region_index}: iteration {iteration}, {best:.3g}")

    result = run_restart(region, objective, plan, restart, progress=on_iteration)
    payload = {
        "plan": plan_json(plan),
        "result": restart_json(result),
        "provenance": objective.provenance.to_dict(),
    }
    store.region_results.put(job_id, region_index, restart, payload)
    return {"region": region_index, "restart": restart, "cost": _num(result.cost)}


def _responses(
    region: Any, default: Weights, tuned: Weights, offset_free: OffsetFree | None
) -> JSON:
    """Design-model step responses: the default tuning of the paper's controller, and the
    tuned weights with the job's controller."""
    from mpctune.sim import step_response

    a = step_response(region, default, plant=PLANT)
    b = step_response(region, tuned, plant=PLANT, **_controller_kwargs(offset_free))

    def series(r: Any) -> JSON:
        y, yn = np.asarray(r.y), np.asarray(r.y_norm)
        return {
            "y1": yn[:, 0].tolist(),
            "y2": yn[:, 1].tolist(),
            "y1_phys": y[:, 0].tolist(),
            "y2_phys": y[:, 1].tolist(),
        }

    return {
        "t": np.asarray(a.t).tolist(),
        "reference": np.asarray(a.reference).tolist(),
        "default": series(a),
        "tuned": series(b),
    }


def _controller_kwargs(offset_free: OffsetFree | None) -> dict[str, Any]:
    return {} if offset_free is None else {"offset_free": offset_free}


def _by_region(results: list[RegionResultRecord]) -> dict[int, list[RegionResultRecord]]:
    grouped: dict[int, list[RegionResultRecord]] = defaultdict(list)
    for r in results:
        grouped[r.region].append(r)
    return dict(sorted(grouped.items()))


def polish_rounds(params: TuneParams) -> int:
    """Polish rounds a tune job runs: ``polish_rounds`` when its plant set has an engine
    stand-in and ``polish_candidates`` is not 0, else 0."""
    if params.polish_candidates == 0 or target_plant(params.resolved_plant_set()) is None:
        return 0
    return params.polish_rounds


def _tunings(
    store: Store, job_id: int, params: TuneParams, only: int | None = None
) -> dict[int, RegionTuning]:
    """Every region's search result (only region ``only``'s if given): the best of its
    stored restarts."""
    preset = preset_of(params)
    grouped = _by_region(store.region_results.list(job_id))
    wanted = params.region_indices() if only is None else [only]
    grouped = {i: rows for i, rows in grouped.items() if i in wanted}
    missing = sorted(set(wanted) - set(grouped))
    if missing:
        raise InvalidInputError(f"regions {missing} have no tuning result")
    return {
        index: assemble_region(
            _region(index),
            plan_from(rows[0].payload["plan"], preset),
            [restart_from(r.payload["result"]) for r in rows],
            ObjectiveProvenance(**rows[0].payload["provenance"]),
        )
        for index, rows in grouped.items()
    }


def _target(params: TuneParams) -> PlantSpec:
    target = target_plant(params.resolved_plant_set())
    if target is None:
        raise InvalidInputError("polish: the job's plant set has no engine stand-in")
    return target


def polish_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Polish one region on the engine stand-in in round ``round``, about ``weights`` (None
    in round 0: the region's search result); returns the :class:`Polish` as JSON."""
    params = _params(args)
    index, k = int(args["region"]), int(args["round"])
    given = args.get("weights")
    weights = (
        _tunings(store, job_id, params, only=index)[index].weights
        if given is None
        else Weights.from_dict(given)
    )
    polish = polish_region(
        _region(index),
        _objective(store, params),
        weights,
        target=_target(params),
        n=params.polish_candidates,
        seed=params.seed + k,
    )
    return polish.to_json()


@contextlib.contextmanager
def _cycle_map(width: int) -> Iterator[Callable[..., Any]]:
    """``map`` over ``width`` processes (the built-in ``map`` for one): drive cycles are
    CPU-bound Python and numba, so they run side by side only in processes of their own;
    the job's other tasks wait for this one."""
    if width <= 1:
        yield map
        return
    with process_pool(width) as pool:
        yield pool.map


def guard_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Close a polish round: the drive-cycle guard over every region's ``polishes`` (as
    :func:`~mpctune.tuning.polish.polish_set` does), a region's candidates side by side on
    this machine's cores; returns the set's ``weights`` after it and the ``round``'s
    record."""
    params = _params(args)
    polishes = [Polish.from_json(p) for p in args["polishes"]]
    width = min(max((len(p.candidates) for p in polishes), default=1), os.cpu_count() or 1)
    with _cycle_map(width) as map_cycles:  # a region's candidates side by side
        weights, polish_round = guard_round(
            {p.region_index: p.tuned for p in polishes},
            polishes,
            plant=_target(params),
            offset_free=controller_option(params),
            map_cycles=map_cycles,
            width=width,
        )
    return {
        "weights": {str(i): w.to_dict() for i, w in weights.items()},
        "round": polish_round.to_json(),
        "kept": polish_round.kept,
    }


def _polished(
    store: Store,
    params: TuneParams,
    polished: JSON | None,
    weights: dict[int, Weights],
    costs: dict[int, float],
    progress: ProgressReporter,
) -> JSON | None:
    """Take the polish rounds' result (``polished``: the last guard's ``weights`` and every
    round) and apply the fallback; ``weights`` and ``costs`` are updated in place.  Returns
    the record kept in the set's provenance, or None (no polish)."""
    if polish_rounds(params) == 0:
        return None
    if polished is None or len(polished["rounds"]) != params.polish_rounds:
        raise InvalidInputError("tune_assemble: the plan's polish rounds have not all run")
    target = _target(params)
    objective = _objective(store, params)
    rounds = tuple(PolishRound.from_json(r) for r in polished["rounds"])
    current = {int(i): Weights.from_dict(w) for i, w in polished["weights"].items()}
    steps: list[FallbackCheck] = []
    if params.cycle_fallback:
        progress(0.0, f"drive cycle on {target.name}: comparing the set with the default weights")
        with _cycle_map(os.cpu_count() or 1) as map_cycles:  # a step's trials side by side
            current, steps = fall_back(
                [_region(i) for i in sorted(current)], objective, current, target=target,
                map_cycles=map_cycles,
            )  # fmt: skip
    result = PolishedSet(current, rounds, tuple(steps))
    for index in result.kept:
        weights[index] = result.weights[index]
        costs[index] = float(objective(_region(index), [weights[index]])[0])
    return {**result.to_dict(target), "cycle_fallback": params.cycle_fallback}


def assemble_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Best restart per region (with the polish rounds' result, then the fallback, on a set
    with an engine stand-in) → controller set with before/after step responses."""
    params = _params(args)
    tunings = _tunings(store, job_id, params)
    weights = {index: t.weights for index, t in tunings.items()}
    costs = {index: t.cost for index, t in tunings.items()}
    polish = _polished(store, params, args.get("polished"), weights, costs, progress)
    entries, responses = [], {}
    for i, (index, tuning) in enumerate(tunings.items()):
        progress(0.2 + 0.8 * i / len(tunings), f"step responses of region {index}")
        entries.append(
            region_entry(
                index,
                tuning.theta,
                weights[index],
                score_default=_num(tuning.default_cost),
                score_tuned=_num(costs[index]),
            )
        )
        responses[str(index)] = _responses(
            _region(index), Weights.default(), weights[index], controller_option(params)
        )
    plants = params.resolved_plant_set()
    option = controller_option(params)
    provenance = {
        "cost_model_id": params.cost_model_id,
        "plant": PLANT if plants is None else plants.name,
        "plant_set": None if plants is None else plants.to_dict(),
        "controller": {
            "offset_free": option is not None,
            "offset_free_option": None if option is None else option.to_dict(),
        },
        "seed": params.seed,
        "preset": params.preset,
        "n_initial": params.n_initial,
        "iterations": params.iterations,
        "n_restarts": params.n_restarts,
        "polish": polish,
        "job_id": job_id,
    }
    controller = store.controller_sets.add(
        regions=entries,
        provenance=provenance,
        job_id=job_id,
        cost_model_id=params.cost_model_id,
        responses=responses,
    )
    return {"controller_set_id": controller.id, "regions": len(entries)}
