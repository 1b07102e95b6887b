"""The campaign's durable orchestration: its rounds as DBOS steps (see
:mod:`mpctune.jobs.campaign` for what a round does).

Every step is idempotent: submitting a round's child job goes through a client key (the
same job comes back), waiting re-reads the store, the propose task returns what the state
recorded.  A worker killed anywhere in a round therefore resumes it where it stood: a
finished child job is not run again, stored items are neither lost nor stored twice, and a
wait resumes with the round's recorded deadline.

Imported by :mod:`mpctune.jobs.workflows` (worker processes only: it imports DBOS).
"""

from __future__ import annotations

import contextlib
import time
from typing import Any

from mpctune.errors import ConflictError, MpctuneError
from mpctune.jobs.campaign import CampaignParams, answered_items, round_answers
from mpctune.jobs.progress import JobCancelledError, is_cancelled
from mpctune.jobs.runtime import worker_store
from mpctune.jobs.workflows import RESULT_POLL_S, _start_task, durable_step
from mpctune.store import Store
from mpctune.store.campaigns import keep_first, load_state, save_state, send_back

JSON = dict[str, Any]
#: How often a waiting round looks at its child job or its answers [s].
WAIT_POLL_S = 0.5
#: Child jobs are admitted with the campaign: the open-job quotas do not apply to them.
UNLIMITED = 1_000_000


class CampaignRoundError(MpctuneError):
    """A round's child job failed (the message names it and why)."""


def _check_cancel(store: Store, job_id: int, child: int | None = None) -> None:
    """Raise JobCancelledError once the campaign was cancelled (cancelling ``child``)."""
    if not is_cancelled(store.jobs.get(job_id)):
        return
    if child is not None:
        from mpctune.jobs.service import cancel_job

        with contextlib.suppress(ConflictError):  # it finished meanwhile
            cancel_job(store, job_id=child)
    raise JobCancelledError(f"job {job_id} was cancelled")


def _update_round(store: Store, job_id: int, round: int, **fields: Any) -> JSON:
    """Set fields of round ``round`` in the state (creating the round); returns it."""
    state = load_state(store, job_id) or {"rounds": []}
    rounds: list[JSON] = state.setdefault("rounds", [])
    found = next((r for r in rounds if int(r["round"]) == round), None)
    if found is None:
        found = {"round": round, "items": [], "regions": []}
        rounds.append(found)
    found.update(fields)
    save_state(store, job_id, state)
    return found


@durable_step("mpctune.campaign.phase")
def _phase(job_id: int, round: int, phase: str, fraction: float) -> None:
    store = worker_store()
    _update_round(store, job_id, round, phase=phase)
    store.jobs.update(job_id, progress=min(fraction, 0.99), message=f"round {round}: {phase}")


@durable_step("mpctune.campaign.child")
def _child(job_id: int, round: int, kind: str, params: JSON) -> int:
    """Submit the round's ``kind`` child job (once: by client key); its id."""
    from mpctune.jobs.admission import Quotas
    from mpctune.jobs.service import submit_job

    store = worker_store()
    _check_cancel(store, job_id)
    parent = store.jobs.get(job_id)
    child = submit_job(
        store,
        kind=kind,
        params=params,
        submitted_by=parent.submitted_by,
        client_key=f"campaign-{job_id}-r{round}-{kind}",
        quotas=Quotas(open_per_user=UNLIMITED, open_total=UNLIMITED),
    )
    _update_round(store, job_id, round, **{f"{kind}_job_id": child.id})
    return child.id


@durable_step("mpctune.campaign.await_job")
def _await_job(job_id: int, round: int, child: int) -> JSON:
    """Wait for a child job to finish; its result (CampaignRoundError if it did not succeed)."""
    from mpctune.store import JobStatus

    store = worker_store()
    while True:
        _check_cancel(store, job_id, child)
        job = store.jobs.get(child)
        if job.status is JobStatus.SUCCEEDED:
            return dict(job.result or {})
        if job.status.is_terminal:
            why = job.error or job.status.value
            raise CampaignRoundError(f"round {round}: {job.kind} job {child} {why}")
        time.sleep(WAIT_POLL_S)


@durable_step("mpctune.campaign.model")
def _record_model(job_id: int, round: int, cost_model_id: int) -> None:
    _update_round(worker_store(), job_id, round, cost_model_id=cost_model_id)


@durable_step("mpctune.campaign.await_answers")
def _await_answers(job_id: int, round: int, fraction: float) -> JSON:
    """Wait until the round's items are answered, the budget is spent or its time is up."""
    store = worker_store()
    params = CampaignParams.model_validate(store.jobs.get(job_id).params)
    state = load_state(store, job_id) or {"rounds": []}
    rounds = state["rounds"]
    current = next(r for r in rounds if int(r["round"]) == round)
    items = current.get("items") or []
    before = sum(round_answers(store, r.get("items") or [])[0] for r in rounds if r is not current)
    ids = list(dict.fromkeys(int(i["trajectory_id"]) for i in items if i["kind"] == "grade"))
    held = [int(i["trajectory_id"]) for i in items if int(i["trajectory_id"]) not in ids]
    deadline = float(current["deadline_epoch"])
    last_message, last_keep = "", 0.0
    sent_back: set[int] = set()
    while True:
        _check_cancel(store, job_id)
        done = answered_items(store, items)
        answered = sum(done)
        compared = {
            int(i["trajectory_id"])
            for i, d in zip(items, done, strict=True)
            if d and i["kind"] == "compare" and int(i["trajectory_id"]) in held
        }
        if compared - sent_back:
            send_back(store, sorted(compared - sent_back))
            sent_back |= compared
        if answered >= len(items):
            outcome = "answered"
        elif before + answered >= params.budget:
            outcome = "budget"
        elif time.time() >= deadline:
            outcome = "timed out"
        else:
            message = f"round {round}: {answered}/{len(items)} answers, waiting for grades"
            if message != last_message:
                store.jobs.update(job_id, progress=min(fraction, 0.99), message=message)
                last_message = message
            if time.monotonic() - last_keep > 5.0:
                # A new model or pool since delivery gets a ranking with the items first.
                keep_first(store, ids, held)
                last_keep = time.monotonic()
            time.sleep(WAIT_POLL_S)
            continue
        _update_round(store, job_id, round, phase=outcome, answered=answered)
        return {"answered": answered, "outcome": outcome}


def orchestrate(job_id: int, params_json: JSON) -> JSON:
    """Run campaign ``job_id`` round after round until its stopping rule ends it."""
    params = CampaignParams.model_validate(params_json)
    span = params.rounds + 1  # the final train, tune and delivery count as one round
    r = 0
    while True:
        r += 1
        base = (r - 1) / span
        _phase(job_id, r, "training", base)
        train = _child(job_id, r, "train", params.train_params(job_id, r).model_dump(mode="json"))
        trained = _await_job(job_id, r, train)
        model_id = int(trained["cost_model_id"])
        _record_model(job_id, r, model_id)
        _phase(job_id, r, "tuning", base + 0.2 / span)
        tune = _child(job_id, r, "tune", params.tune_params(model_id, r).model_dump(mode="json"))
        _await_job(job_id, r, tune)
        _phase(job_id, r, "proposing", base + 0.6 / span)
        args = {"round": r, "params": params.model_dump(mode="json")}
        outcome: JSON = _start_task(job_id, "campaign_propose", args, None).get_result(
            polling_interval_sec=RESULT_POLL_S
        )
        if outcome.get("stop"):
            return outcome
        _await_answers(job_id, r, base + 0.7 / span)
