"""The tune job's tasks in-process (no DBOS): plan → initial per region → restarts → assemble.

The initial batch is scored once per region (``tune_initial``); every restart task works from
that plan, and together they reproduce the numerical core's ``tune_region`` exactly.
"""

from __future__ import annotations

from typing import Any

import pytest

from mpctune.errors import InvalidInputError
from mpctune.jobs import tasks
from mpctune.jobs.params import TuneParams
from mpctune.jobs.progress import ProgressReporter
from mpctune.jobs.tune import controller_option, objective_for, plan_from, preset_of, restart_from
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.store import Store
from mpctune.tuning import polish_set, target_plant, tune_region

BUDGET = {"n_initial": 4, "iterations": 3, "n_restarts": 2, "seed": 9}


def _run(store: Store, job_id: int, task: str, args: dict[str, object]) -> dict[str, object]:
    return tasks.run(store, job_id, task, args, ProgressReporter(store.jobs, job_id, record=False))


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_restarts_share_one_initial_batch_and_match_tune_region(
    store: Store, cost_model_id: int
) -> None:
    params = {"cost_model_id": cost_model_id, "regions": [3, 8], "offset_free": True, **BUDGET}
    job = store.jobs.create("tune", params, None)
    plan = _run(store, job.id, "tune_plan", params)
    assert plan["regions"] == [3, 8]
    assert plan["units"] == [[3, 0], [3, 1], [8, 0], [8, 1]]

    initial = {r: _run(store, job.id, "tune_initial", {**plan, "region": r}) for r in (3, 8)}
    for r, k in [(8, 1), (3, 0), (8, 0), (3, 1)]:  # any order, as workers would take them
        _run(
            store,
            job.id,
            "tune_region",
            {**plan, "region": r, "restart": k, "plan": initial[r]["plan"]},
        )
    stored = store.region_results.list(job.id)
    assert sorted([row.region, row.restart] for row in stored) == plan["units"]

    tune_params = TuneParams.model_validate(params)
    preset = preset_of(tune_params)
    assert tune_params.uses_offset_free()  # the job tunes the offset-free controller
    objective = objective_for(store, cost_model_id, offset_free=controller_option(tune_params))
    assert rows_provenance(store, job.id)["offset_free"] == objective.offset_free.to_dict()  # type: ignore[union-attr]
    region = default_regions().regions[8]
    expected = tune_region(region, objective, preset=preset, seed=BUDGET["seed"])
    rows = [row for row in stored if row.region == 8]
    assert plan_from(rows[0].payload["plan"], preset).starts == tuple(
        r.start for r in expected.restarts
    )
    by_restart = sorted(
        (restart_from(row.payload["result"]) for row in rows), key=lambda r: r.restart
    )
    assert tuple(by_restart) == expected.restarts

    assembled = _run(store, job.id, "tune_assemble", plan)
    controller = store.controller_sets.get(int(assembled["controller_set_id"]))  # type: ignore[call-overload]
    assert [e["region"] for e in controller.regions] == [3, 8]
    assert controller.provenance["controller"]["offset_free"] is True


def rows_provenance(store: Store, job_id: int) -> dict[str, Any]:
    """The objective provenance stored with the job's first region result."""
    return dict(store.region_results.list(job_id)[0].payload["provenance"])


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_a_restart_refuses_another_regions_plan(store: Store, cost_model_id: int) -> None:
    params = {"cost_model_id": cost_model_id, "regions": [1, 2], **BUDGET}
    job = store.jobs.create("tune", params, None)
    plan = _run(store, job.id, "tune_plan", params)
    of_region_1 = _run(store, job.id, "tune_initial", {**plan, "region": 1})
    with pytest.raises(InvalidInputError, match="plan"):
        _run(
            store,
            job.id,
            "tune_region",
            {**plan, "region": 2, "restart": 0, "plan": of_region_1["plan"]},
        )


def run_polish_rounds(store: Store, job_id: int, plan: dict[str, Any]) -> dict[str, Any] | None:
    """The polish rounds as the tune workflow runs them: per round a ``tune_polish`` task per
    region, then ``tune_guard``; what ``tune_assemble`` takes as ``polished``."""
    polished: dict[str, Any] | None = None
    for k in range(plan["polish_rounds_run"]):
        current = None if polished is None else polished["weights"]
        polishes = [
            _run(
                store,
                job_id,
                "tune_polish",
                {**plan, "region": r, "round": k, "weights": current and current[str(r)]},
            )
            for r in plan["regions"]
        ]
        guarded = _run(store, job_id, "tune_guard", {**plan, "polishes": polishes})
        earlier = [] if polished is None else polished["rounds"]
        polished = {"weights": guarded["weights"], "rounds": [*earlier, guarded["round"]]}
    return polished


@pytest.mark.slow
@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_a_set_with_the_engine_stand_in_is_polished_there_and_says_so(
    store: Store, cost_model_id: int
) -> None:
    pair = {"name": "pair", "plants": ["airpath4", "wahlstrom"], "guard": True}
    budget = {"n_initial": 2, "iterations": 0, "n_restarts": 1, "seed": 3}
    sets, plans = {}, {}
    for polish in (6, 0):
        params = {
            "cost_model_id": cost_model_id,
            "regions": [6, 9],
            "plant_set": pair,
            "polish_candidates": polish,
            **budget,
        }
        job = store.jobs.create("tune", params, None)
        plan = plans[polish] = _run(store, job.id, "tune_plan", params)
        for r in (6, 9):
            initial = _run(store, job.id, "tune_initial", {**plan, "region": r})
            _run(store, job.id, "tune_region", {**plan, "region": r, "restart": 0, **initial})
        polished = run_polish_rounds(store, job.id, plan)
        assert (polished is None) == (polish == 0)
        if polished is not None:  # the assemble refuses a plan whose polish has not run
            with pytest.raises(InvalidInputError, match="polish rounds"):
                _run(store, job.id, "tune_assemble", plan)
        assembled = _run(store, job.id, "tune_assemble", {**plan, "polished": polished})
        sets[polish] = store.controller_sets.get(int(assembled["controller_set_id"]))  # type: ignore[call-overload]
    assert (plans[6]["polish_rounds_run"], plans[0]["polish_rounds_run"]) == (2, 0)
    record = sets[6].provenance["polish"]
    assert record["plant"] == "wahlstrom" and record["factor"] == 3.0
    assert record["cycle_fallback"] is True  # the default
    assert len(record["rounds"]) == 2  # the default
    for polish_round in record["rounds"]:
        assert [region["region"] for region in polish_round["regions"]] == [6, 9]
        for region in polish_round["regions"]:
            assert region["evaluations"] == 1 + 6 + 3
            assert all(c["cost"] < region["cost_before"] for c in region["candidates"])
        assert polish_round["kept"] == [c["region"] for c in polish_round["cycle"] if c["kept"]]
    assert record["fell_back"] == sorted({c["region"] for c in record["fallback"] if c["kept"]})
    kept = {i for r in record["rounds"] for i in r["kept"]} | set(record["fell_back"])
    assert record["kept"] == sorted(kept)
    assert sets[0].provenance["polish"] is None

    # The tasks reproduce the numerical core's polish_set, run in one process, exactly.
    params = TuneParams.model_validate({"plant_set": pair})
    objective = objective_for(store, cost_model_id, plants=params.resolved_plant_set())
    target = target_plant(params.resolved_plant_set())
    assert target is not None
    searched = {e["region"]: Weights.from_dict(e) for e in sets[0].regions}
    regions = [default_regions().regions[i] for i in (6, 9)]
    expected = polish_set(regions, objective, searched, target=target, n=6, seed=3)
    assert record == {**expected.to_dict(target), "cycle_fallback": True}
    assert {e["region"]: Weights.from_dict(e) for e in sets[6].regions} == expected.weights


def test_a_polish_needs_two_candidates_or_none() -> None:
    with pytest.raises(ValueError, match="at least 2 candidates"):
        TuneParams.model_validate({"polish_candidates": 1})
    assert TuneParams.model_validate({}).polish_candidates == 128
    assert TuneParams.model_validate({}).polish_rounds == 2
    assert TuneParams.model_validate({}).cycle_fallback is True
    with pytest.raises(ValueError, match="cycle_fallback"):
        TuneParams.model_validate({"cycle_fallback": "sometimes"})
    with pytest.raises(ValueError, match="polish_rounds"):
        TuneParams.model_validate({"polish_rounds": 0})
