"""A refinement session's durable orchestration (see :mod:`mpctune.jobs.refine`).

Iterations of: the ``refine_propose`` task (a DBOS task workflow: idempotent by the state
it records), then a wait for the bench's uploads and the calibrators' grades (a step that
re-reads the store, so a worker killed while waiting resumes the wait with the runs'
recorded deadlines).  Imported by :mod:`mpctune.jobs.workflows` (worker processes only).
"""

from __future__ import annotations

import time
from typing import Any

from mpctune.jobs.progress import JobCancelledError, is_cancelled
from mpctune.jobs.refine import RefineParams, run_answers, run_status
from mpctune.jobs.runtime import worker_store
from mpctune.jobs.workflows import RESULT_POLL_S, _start_task, durable_step
from mpctune.store.bench_runs import bench_runs, load_state, save_state

JSON = dict[str, Any]
#: How often a waiting iteration looks at the bench's uploads and the grades [s].
WAIT_POLL_S = 0.5


@durable_step("mpctune.refine.await_runs")
def _await_runs(job_id: int, iteration: int, fraction: float) -> JSON:
    """Wait until every run of ``iteration`` is uploaded and answered (graded or compared,
    as the session's ``evidence`` asks) or past its deadline; runs without an upload by
    then are withdrawn."""
    store = worker_store()
    params = RefineParams.model_validate(store.jobs.get(job_id).params)
    last = ""
    while True:
        if is_cancelled(store.jobs.get(job_id)):
            raise JobCancelledError(f"job {job_id} was cancelled")
        state = load_state(store, job_id) or {"runs": []}
        runs = [r for r in state["runs"] if int(r["iteration"]) == iteration]
        uploads = {u.run_id: u for u in bench_runs(store, job_id)}
        answers = run_answers(store, state["runs"], uploads)
        status = {int(r["id"]): run_status(params, r, uploads, answers) for r in runs}
        waiting = [r for r in runs if status[int(r["id"])] in ("requested", "uploaded")]
        late = [r for r in waiting if time.time() >= float(r["deadline_epoch"])]
        if late:
            for r in late:
                if int(r["id"]) not in uploads:
                    r["withdrawn"] = True
            save_state(store, job_id, state)
            waiting = [r for r in waiting if r not in late]
        if not waiting:
            return {"answered": sum(1 for r in runs if status[int(r["id"])] == "answered")}
        on_bench = sum(1 for r in waiting if int(r["id"]) not in uploads)
        message = (
            f"iteration {iteration}: {on_bench} runs on the bench ({params.bench}), "
            f"{len(waiting) - on_bench} waiting for the calibrators"
        )
        if message != last:
            store.jobs.update(job_id, progress=min(fraction, 0.99), message=message)
            last = message
        time.sleep(WAIT_POLL_S)


def orchestrate(job_id: int, params_json: JSON) -> JSON:
    """Run session ``job_id`` iteration after iteration until every region is closed."""
    params = RefineParams.model_validate(params_json)
    it = 0
    while True:
        it += 1
        args = {"iteration": it, "params": params.model_dump(mode="json")}
        outcome: JSON = _start_task(job_id, "refine_propose", args, None).get_result(
            polling_interval_sec=RESULT_POLL_S
        )
        if outcome.get("stop"):
            return outcome
        _await_runs(job_id, it, it / (params.runs_per_region + 1))
