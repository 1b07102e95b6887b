"""A tune job on a plant set with the engine stand-in, run by two workers: the polish there
runs as one task per region and round plus a drive-cycle guard per round, spread over the
workers, and the controller set is exactly what the numerical core's ``polish_set`` gives."""

from __future__ import annotations

import pytest
from sqlalchemy import create_engine, text

from mpctune.jobs.engine import system_database_url
from mpctune.jobs.params import TuneParams
from mpctune.jobs.service import submit_job
from mpctune.jobs.tune import objective_for
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.store import JobStatus, Store
from mpctune.tuning import polish_set, target_plant

from .conftest import Workers, is_finished, wait_for

REGIONS = [6, 9]
PAIR = {"name": "pair", "plants": ["airpath4", "wahlstrom"], "guard": True}
PARAMS = {"regions": REGIONS, "plant_set": PAIR, "n_initial": 2, "iterations": 0,
          "n_restarts": 1, "polish_candidates": 4, "seed": 4}  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)
def test_the_polish_runs_as_tasks_on_both_workers_and_matches_polish_set(
    store: Store, workers: Workers, cost_model_id: int, database_url: str
) -> None:
    workers.start("p0")
    workers.start("p1")
    job = submit_job(
        store, kind="tune", params={"cost_model_id": cost_model_id, **PARAMS}, submitted_by=None
    )
    done = wait_for(store, job.id, is_finished, timeout_s=300, describe=workers.logs)
    assert done.status is JobStatus.SUCCEEDED, done.error
    assert done.result is not None
    controller = store.controller_sets.get(int(done.result["controller_set_id"]))
    record = controller.provenance["polish"]
    assert [[r["region"] for r in k["regions"]] for k in record["rounds"]] == [REGIONS] * 2

    # plan, 2 initial, 2 restarts, 2 rounds × (2 polishes + 1 guard), assemble
    engine = create_engine(system_database_url(database_url))
    with engine.connect() as conn:
        rows = conn.execute(
            text(
                "SELECT executor_id, count(*) FROM dbos.workflow_status "
                "WHERE queue_name = 'mpctune_tasks' GROUP BY executor_id"
            )
        ).fetchall()
    engine.dispose()
    by_worker = {str(executor): int(n) for executor, n in rows}
    assert sum(by_worker.values()) == 1 + 2 + 2 + 2 * 3 + 1, by_worker
    assert set(by_worker) == {"p0", "p1"}, by_worker

    # The same search result polished in one process gives the same set and record.
    params = TuneParams.model_validate(PARAMS)
    plants = params.resolved_plant_set()
    target = target_plant(plants)
    assert target is not None
    searched = {}
    for index in REGIONS:
        (row,) = [r for r in store.region_results.list(job.id) if r.region == index]
        searched[index] = Weights.from_dict(row.payload["result"]["weights"])
    expected = polish_set(
        [default_regions().regions[i] for i in REGIONS],
        objective_for(store, cost_model_id, plants=plants),
        searched,
        target=target,
        n=4,
        seed=4,
    )
    assert record == {**expected.to_dict(target), "cycle_fallback": True}
    assert {e["region"]: Weights.from_dict(e) for e in controller.regions} == expected.weights
