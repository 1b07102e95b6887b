"""The ``campaign_propose`` task: one round's candidates, the stopping rule, the items.

Runs on the task queue (CPU-bound: it simulates every region's candidates).  Given the
round's trained model and tune job it rebuilds the campaign's :class:`~mpctune.campaign.
Ledger` from the store (the responses shown in earlier rounds and the human grades and
comparisons given on them), delivers each region's pessimistic pick with its confidence,
checks the stopping rule, and either finishes the campaign (a controller set of the
delivered weights) or stores the round's items for the Grade and Compare pages.

Idempotent: a round whose items (or final delivery) are recorded in the state returns what
was recorded; a re-run before that recomputes the same seeded plan, whose trajectory keys
find the rows a crashed run may have stored.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Any

import numpy as np

from mpctune.campaign import (
    Delivery,
    Ledger,
    ProposalConfig,
    RegionCandidates,
    RoundSummary,
    StoppingRule,
    deliver,
    pair_accuracy,
    propose_round,
    region_candidates,
    safe_candidates,
    stage_plan,
    stop_reason,
)
from mpctune.costmodel import CostModel
from mpctune.errors import InvalidInputError
from mpctune.jobs.campaign import CampaignParams, round_answers
from mpctune.jobs.controllers import region_entry
from mpctune.jobs.progress import ProgressReporter
from mpctune.mpc import Weights
from mpctune.store import Store, TrajectoryIn, TrajectorySource
from mpctune.store.campaigns import add_round_items, answer_counts, load_state, save_state
from mpctune.store.models import utcnow

JSON = dict[str, Any]


def _model(store: Store, cost_model_id: int) -> CostModel:
    return CostModel.from_bytes(store.cost_models.get(cost_model_id).artifact)


def tuning_run(store: Store, tune_job_id: int, params: CampaignParams) -> Any:
    """The :class:`~mpctune.tuning.TuningRun` a finished tune job stored, rebuilt."""
    from mpctune.jobs.tune import plan_from, preset_of, restart_from
    from mpctune.plant import default_regions
    from mpctune.tuning import TuningRun
    from mpctune.tuning.objectives import ObjectiveProvenance
    from mpctune.tuning.region import assemble_region

    tune = params.tune_params(None, 0)
    preset = preset_of(tune)
    grouped: dict[int, list[Any]] = defaultdict(list)
    for row in store.region_results.list(tune_job_id):
        grouped[row.region].append(row)
    regions = default_regions().regions
    tunings = []
    for index, rows in sorted(grouped.items()):
        first = rows[0].payload
        tunings.append(
            assemble_region(
                regions[index],
                plan_from(first["plan"], preset),
                [restart_from(r.payload["result"]) for r in rows],
                ObjectiveProvenance(**first["provenance"]),
            )
        )
    if not tunings:
        raise InvalidInputError(f"tune job {tune_job_id} stored no region results")
    return TuningRun(tuple(tunings), preset, tune.seed, tunings[0].provenance)


def rebuild_ledger(store: Store, rounds: list[JSON]) -> tuple[Ledger, dict[int, int]]:
    """The campaign's ledger from its stored items and their answers; ``{trajectory id:
    ledger key}``.  A comparison belongs to the later round of its two responses."""
    ledger = Ledger()
    keys: dict[int, int] = {}
    round_of: dict[int, int] = {}
    for r in rounds:
        for item in r.get("items") or []:
            tid = int(item["trajectory_id"])
            if tid in keys:
                continue
            t = store.trajectories.get(tid)
            assert t.weights is not None  # campaign items are closed-loop responses
            keys[tid] = ledger.add_response(
                t.region,
                Weights.from_dict(t.weights),
                t.features,
                round=int(r["round"]),
                source=str(item["source"]),
            )
            round_of[tid] = int(r["round"])
    answers = answer_counts(store, list(keys))
    # Rater ids as the train job names them, so the model's rater effects apply to them.
    for tid, grade, user, _ in answers.grades:
        ledger.add_grade(keys[tid], grade, rater=str(user), round=round_of[tid])
    for a, b, outcome, user, _ in answers.comparisons:
        if a in keys and b in keys and a != b:
            ledger.add_comparison(
                keys[a], keys[b], outcome, rater=str(user), round=max(round_of[a], round_of[b])
            )
    return ledger, keys


def _delivery_json(d: Delivery, allocated: int = 0, need: float | None = None) -> JSON:
    return {
        "region": d.region_index,
        "source": d.source,
        "mean": d.mean,
        "std": d.std,
        "confidence": d.confidence,
        "allocated": allocated,
        "need": need,
    }


def history(
    store: Store, rounds: list[JSON], ledger: Ledger, deliveries: list[Delivery]
) -> list[RoundSummary]:
    """Summaries of the finished rounds: round k's answers, the delivered results after it
    (round k + 1's model; ``deliveries`` for the last), and round k's model's accuracy on
    round k's comparisons."""
    out = []
    for i, r in enumerate(rounds):
        after = rounds[i + 1]["regions"] if i + 1 < len(rounds) else None
        means = [e["mean"] for e in after] if after else [d.mean for d in deliveries]
        stds = [e["std"] for e in after] if after else [d.std for d in deliveries]
        accuracy = pair_accuracy(_model(store, int(r["cost_model_id"])), ledger, int(r["round"]))
        answered, _ = round_answers(store, r.get("items") or [])
        out.append(RoundSummary(int(r["round"]), answered, tuple(means), tuple(stds), accuracy))
    return out


def _trajectories(
    job_id: int, round: int, staged: list[tuple[Any, int]], ledger: Ledger, keys: list[str]
) -> list[TrajectoryIn]:
    """Simulate the staged responses (one per ledger key) as trajectories to store."""
    from mpctune.features import EXTENDED
    from mpctune.plant import default_regions
    from mpctune.sim import step_responses

    regions = default_regions().regions
    shown = [ledger.responses[k] for k in dict.fromkeys(key for _, key in staged)]
    responses = step_responses([regions[r.region_index] for r in shown], [r.weights for r in shown])
    return [
        TrajectoryIn(
            region=r.region_index,
            source=TrajectorySource.CLOSED_LOOP,
            t=resp.t,
            y_norm=resp.y_norm,
            y_phys=resp.y,
            reference=resp.reference,
            y0=resp.y0,
            feature_set=EXTENDED.name,
            feature_version=EXTENDED.version,
            features=r.features,
            u=resp.u,
            weights=r.weights.to_dict(),
            key=key,
            job_id=job_id,
        )
        for r, resp, key in zip(shown, responses, keys, strict=True)
    ]


def _answerable(staged: list[tuple[Any, int]]) -> list[tuple[Any, int]]:
    """One item per response and round, a comparison where the plan has one.

    The pages show a person each response once, so a plan's repeat of a grade could only
    be answered by someone else; and a graded response falls behind every ungraded one in
    the Compare page's order, so a grade of a response to compare would keep its pair from
    being shown.  The budget such items would have used goes to the next round.
    """
    compared = {key for proposal, key in staged if proposal.kind == "compare"}
    seen: set[int] = set()
    out = []
    for proposal, key in staged:
        if key in seen or (proposal.kind == "grade" and key in compared):
            continue
        seen.add(key)
        out.append((proposal, key))
    return out


def _finish(
    store: Store,
    job_id: int,
    state: JSON,
    current: JSON,
    deliveries: list[Delivery],
    cands: list[RegionCandidates],
    run: Any,
    reason: str,
    params: CampaignParams,
) -> JSON:
    """Store the delivered set, mark the round final; the campaign's result."""
    from mpctune.jobs.tune import _responses

    plants = params.resolved_plant_set()

    by_index = {t.region_index: t for t in run.regions}
    entries, responses = [], {}
    for d in deliveries:
        tuning = by_index[d.region_index]
        entries.append(
            region_entry(
                d.region_index,
                tuning.theta,
                d.weights,
                score_default=None
                if not math.isfinite(tuning.default_cost)
                else tuning.default_cost,
                score_tuned=10.0 - d.mean,
            )
        )
        region = _region(d.region_index)
        responses[str(d.region_index)] = _responses(region, Weights.default(), d.weights, None)
    controller = store.controller_sets.add(
        regions=entries,
        provenance={
            "campaign_job_id": job_id,
            "cost_model_id": current["cost_model_id"],
            "tune_job_id": current["tune_job_id"],
            "plant": "airpath4",
            "plant_set": None if plants is None else plants.to_dict(),
            "controller": {"offset_free": False, "offset_free_option": None},
            "job_id": job_id,
            "stop_reason": reason,
        },
        job_id=job_id,
        cost_model_id=int(current["cost_model_id"]),
        responses=responses,
    )
    current.update(
        final=True, phase="final", items=[], regions=[_delivery_json(d) for d in deliveries]
    )
    state.update(stop_reason=reason, controller_set_id=controller.id)
    save_state(store, job_id, state)
    return result_of(store, state)


def _region(index: int) -> Any:
    from mpctune.plant import default_regions

    return default_regions().regions[index]


def result_of(store: Store, state: JSON) -> JSON:
    """The campaign job's result: its set, rounds, answers and per-region delivery."""
    rounds = state["rounds"]
    answered = sum(round_answers(store, r.get("items") or [])[0] for r in rounds)
    return {
        "stop": True,
        "controller_set_id": state["controller_set_id"],
        "stop_reason": state["stop_reason"],
        "rounds": len(rounds) - 1,
        "answers": answered,
        "regions": rounds[-1]["regions"],
    }


def propose_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Deliver, check the stopping rule, then finish or store round ``args["round"]``'s items.

    Returns ``{"stop": False, "items": n}`` or the campaign's result (``"stop": True``).
    """
    params = CampaignParams.model_validate(args["params"])
    r = int(args["round"])
    state = load_state(store, job_id) or {"rounds": []}
    rounds: list[JSON] = state["rounds"]
    current = next(x for x in rounds if int(x["round"]) == r)
    if current.get("final"):
        return result_of(store, state)
    if current.get("items"):
        return {"stop": False, "items": len(current["items"])}
    progress(0.0, f"round {r}: simulating every region's candidates")
    model = _model(store, int(current["cost_model_id"]))
    run = tuning_run(store, int(current["tune_job_id"]), params)
    rng = np.random.default_rng(np.random.SeedSequence(params.seed, spawn_key=(job_id, r)))
    regions = [_region(i) for i in params.region_indices()]
    cands = region_candidates(run, regions, model, rng, n_local=params.n_local)
    plants = params.resolved_plant_set()
    if plants is not None:
        from mpctune.tuning import LearnedCost

        progress(0.3, f"round {r}: checking the candidates on the plant set {plants.name}")
        objective = LearnedCost(model=model, plants=plants)
        cands = [safe_candidates(c, _region(c.region_index), objective) for c in cands]
    earlier = [x for x in rounds if int(x["round"]) < r]
    ledger, tids = rebuild_ledger(store, earlier)
    evidence = params.evidence()
    deliveries = [deliver(c, ledger, model, evidence=evidence) for c in cands]
    rule = StoppingRule(
        budget=params.budget,
        min_gain=params.min_gain,
        patience=params.patience,
        agreement_std=params.agreement_std,
        agreement_accuracy=params.agreement_accuracy,
    )
    summaries = history(store, earlier, ledger, deliveries)
    reason = stop_reason(rule, summaries) if summaries else None
    if reason is None and r > params.rounds:
        reason = "rounds"
    n_items = params.items_for_round(r, sum(s.answers for s in summaries))
    if reason is None and n_items == 0:
        reason = "budget"
    if reason is not None:
        return _finish(store, job_id, state, current, deliveries, cands, run, reason, params)
    progress(0.6, f"round {r}: choosing {n_items} items")
    plan = propose_round(cands, ledger, model, n_items, ProposalConfig(evidence=evidence))
    staged = _answerable(stage_plan(plan, cands, ledger, round=r))
    by_key = {key: tid for tid, key in tids.items()}
    new_keys = list(dict.fromkeys(key for _, key in staged))
    names: dict[int, str] = {}
    for p, key in staged:
        names.setdefault(key, f"campaign{job_id}:r{r}:{p.region_index}:{p.candidate}")
    # Compare items first in the pages' cold-start order, then grade items.
    order = sorted(
        new_keys, key=lambda k: 0 if any(p.kind == "compare" for p, q in staged if q == k) else 1
    )
    items_in = _trajectories(job_id, r, staged, ledger, [names[k] for k in new_keys])
    by_name = {t.key: t for t in items_in}
    grade_first = [names[k] for p, k in staged if p.kind == "grade"]
    graded = set(grade_first)
    compare_only = [names[k] for k in order if names[k] not in graded]
    stored = add_round_items(
        store,
        [by_name[names[k]] for k in order],
        grade_first=list(dict.fromkeys(grade_first)),
        compare_only=compare_only,
    )
    tid_of = dict(zip([names[k] for k in order], stored, strict=True))
    current["items"] = [
        {
            "trajectory_id": tid_of[names[key]],
            "key": names[key],
            "region": p.region_index,
            "kind": p.kind,
            "reason": p.reason,
            "against": None if p.against is None else by_key.get(p.against),
            "source": ledger.responses[key].source,
        }
        for p, key in staged
    ]
    current["regions"] = [
        _delivery_json(d, plan.allocation.get(d.region_index, 0), plan.needs.get(d.region_index))
        for d in deliveries
    ]
    now = utcnow()
    current.update(
        phase="waiting",
        delivered_at=now.isoformat(),
        deadline_epoch=now.timestamp() + params.round_timeout_s,
    )
    save_state(store, job_id, state)
    return {"stop": False, "items": len(current["items"])}
