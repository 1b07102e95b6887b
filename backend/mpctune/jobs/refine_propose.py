"""The ``refine_propose`` task: one iteration of a refinement session's proposals.

Runs on the task queue (CPU-bound: the twin simulates every region's candidate settings).
From the store it rebuilds what the bench has shown so far — every run's upload, its grades
and the comparisons with the incumbent's run — updates each region's incumbent on evidence,
fits the twin-vs-bench gap model, and either proposes the region's next run or closes it.
When every region is closed it stores the result set.

Idempotent: an iteration whose runs are recorded in the state returns what was recorded; a
re-run before that recomputes the same seeded proposals.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mpctune.conventions import GRADE_MAX
from mpctune.costmodel import CostModel
from mpctune.jobs.controllers import region_entry, weights_by_region
from mpctune.jobs.progress import ProgressReporter
from mpctune.jobs.refine import RefineParams, RunAnswers, run_answers
from mpctune.mpc import Weights
from mpctune.refine.update import (
    Evidence,
    GapModel,
    beats_incumbent,
    choose_next,
    comparison_delta,
)
from mpctune.store import Store
from mpctune.store.bench_runs import bench_runs, load_state, save_state
from mpctune.store.models import utcnow
from mpctune.tuning.knobs import KNOB_NAMES, TrustRegion, apply_knobs

JSON = dict[str, Any]


def _twin_scores(
    region: Any, weights: list[Weights], model: CostModel, params: RefineParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Learned grade, its spread, and whether the twin's response is safe, per setting
    (the bench's scenario: the start point held ``precondition_s`` before the step)."""
    from mpctune.sim import step_responses

    responses = step_responses(
        region, weights, plant=params.twin, precondition_s=params.precondition_s
    )
    features = [r.features for r in responses]
    # The learned cost on the grade scale: the ensemble's mean grade less how far the
    # response lies beyond the graded range (GradedRange.excess), so that the networks'
    # flat extrapolation there cannot make a far-out response look good.
    grade = GRADE_MAX - model.badness(features)
    prediction = model.predict_with_uncertainty(features)
    safe = np.array(
        [
            f.failure is None or not (f.failure.unacceptable or any(f.failure.chattering))
            for f in features
        ],
        dtype=bool,
    )
    return np.asarray(grade), np.asarray(prediction.std), safe


def _init_state(store: Store, job_id: int, params: RefineParams) -> JSON:
    cset = store.controller_sets.get(params.controller_set_id)
    regions = params.regions or sorted(int(e["region"]) for e in cset.regions)
    return {
        "iteration": 0,
        "phase": "proposing",
        "cost_model_id": params.cost_model_id or cset.cost_model_id,
        "regions": {str(r): {"status": "open", "incumbent_run": None} for r in regions},
        "runs": [],
    }


def _new_run(state: JSON, region: int, knobs: np.ndarray, weights: Weights, **fields: Any) -> JSON:
    runs: list[JSON] = state["runs"]
    attempt = 1 + sum(1 for r in runs if int(r["region"]) == region)
    run = {
        "id": len(runs) + 1,
        "region": region,
        "attempt": attempt,
        "knobs": [float(a) for a in knobs],
        "weights": weights.to_dict(),
        **fields,
    }
    runs.append(run)
    return run


def _incumbent(runs: list[JSON], answers: dict[int, RunAnswers], params: RefineParams) -> JSON:
    """The region's incumbent: its first (offline) run, replaced in run order by each
    candidate that beats the incumbent it was compared with on evidence."""
    inc = runs[0]
    none = RunAnswers([])
    for run in runs[1:]:
        if run.get("against") != inc["id"]:
            continue
        mine, theirs = answers.get(int(run["id"]), none), answers.get(int(inc["id"]), none)
        if beats_incumbent(
            mine.grades,
            theirs.grades,
            noise_std=params.grade_noise,
            preferred=mine.preferred,
            tied=params.tie_to_twin and mine.compared > 0,
            twin_gain=float(run["twin_grade"]) - float(inc["twin_grade"]),
        ):
            inc = run
    return inc


def _evidence(
    runs: list[JSON], answers: dict[int, RunAnswers], params: RefineParams
) -> list[Evidence]:
    """The region's bench verdicts as observations of bench grades (see
    :mod:`mpctune.refine.update`): grades as they are, a comparison as the compared run's
    estimate plus :func:`~mpctune.refine.update.comparison_delta`."""
    out: list[Evidence] = []
    estimate: dict[int, float] = {}
    none = RunAnswers([])
    by_id = {int(r["id"]): r for r in runs}
    for run in runs:
        rid, got = int(run["id"]), answers.get(int(run["id"]), none)
        knobs, twin = np.asarray(run["knobs"], dtype=np.float64), float(run["twin_grade"])
        if got.grades:
            estimate[rid] = float(np.mean(got.grades))
            noise = params.grade_noise / len(got.grades) ** 0.5
            out.append(Evidence(knobs, twin, estimate[rid], noise))
            continue
        other = run.get("against")
        if other is None or not got.compared:
            continue
        ref_twin = float(by_id[int(other)]["twin_grade"])
        # an ungraded reference is taken at its twin grade: the session learns differences
        ref = estimate.get(int(other), ref_twin)
        delta = comparison_delta(twin - ref_twin, got.preferred, params.min_detectable)
        estimate[rid] = ref + delta
        out.append(Evidence(knobs, twin, estimate[rid], params.comparison_noise))
    return out


@dataclass(frozen=True)
class _Context:
    """What every region's proposal of one iteration reads."""

    model: CostModel
    base: dict[int, Weights]
    trust: TrustRegion
    answers: dict[int, RunAnswers]
    rng: np.random.Generator
    regions: tuple[Any, ...]


def _next_run(state: JSON, index: int, ctx: _Context, params: RefineParams, fields: JSON) -> bool:
    """Propose region ``index``'s next run into ``state`` (True) or close it (False)."""
    entry = state["regions"][str(index)]
    mine = [r for r in state["runs"] if int(r["region"]) == index]
    base, model, region = ctx.base[index], ctx.model, ctx.regions[index]
    if not mine:  # the incumbent's own bench run first
        g, s, _ = _twin_scores(region, [base], model, params)
        run = _new_run(
            state,
            index,
            np.zeros(len(KNOB_NAMES)),
            base,
            purpose="incumbent",
            twin_grade=float(g[0]),
            twin_std=float(s[0]),
            predicted=None,
            expected_improvement=None,
            against=None,
            **fields,
        )
        entry.update(incumbent_run=run["id"], baseline_run=run["id"])
        return True
    inc = _incumbent(mine, ctx.answers, params)
    entry["incumbent_run"] = inc["id"]
    if len(mine) >= params.runs_per_region:
        entry.update(status="closed", reason="run budget used")
        return False
    trust = ctx.trust
    gap = GapModel.fit(_evidence(mine, ctx.answers, params), radius=trust.radius)
    candidates = trust.candidates(ctx.rng, params.n_candidates, around=np.asarray(inc["knobs"]))
    weights = [apply_knobs(base, a) for a in candidates]
    g, s, safe = _twin_scores(region, weights, model, params)
    safe &= g >= float(inc["twin_grade"]) - params.safety_margin
    choice = choose_next(
        candidates,
        g,
        safe,
        gap,
        incumbent=np.asarray(inc["knobs"]),
        incumbent_twin_grade=float(inc["twin_grade"]),
        tried=np.array([r["knobs"] for r in mine]),
        radius=trust.radius,
        min_improvement=params.min_improvement,
    )
    if choice.index is None:
        entry.update(status="closed", reason=choice.reason)
        return False
    i = choice.index
    _new_run(
        state,
        index,
        candidates[i],
        weights[i],
        purpose="candidate",
        twin_grade=float(g[i]),
        twin_std=float(s[i]),
        predicted=choice.predicted,
        expected_improvement=choice.expected_improvement,
        against=inc["id"],
        **fields,
    )
    return True


def propose_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Propose iteration ``args["iteration"]``'s runs, or finish the session.

    Returns ``{"stop": False, "runs": n}`` or the session's result (``"stop": True``).
    """
    from mpctune.plant import default_regions

    params = RefineParams.model_validate(args["params"])
    it = int(args["iteration"])
    state = load_state(store, job_id) or _init_state(store, job_id, params)
    if state.get("controller_set_id") is not None:
        return result_of(state)
    if int(state["iteration"]) >= it:
        return {"stop": False, "runs": sum(1 for r in state["runs"] if r["iteration"] == it)}
    uploads = {u.run_id: u for u in bench_runs(store, job_id)}
    artifact = store.cost_models.get(int(state["cost_model_id"])).artifact
    ctx = _Context(
        model=CostModel.from_bytes(artifact),
        base=weights_by_region(store.controller_sets.get(params.controller_set_id).regions),
        trust=TrustRegion(params.trust_factor),
        answers=run_answers(store, state["runs"], uploads),
        rng=np.random.default_rng(np.random.SeedSequence(params.seed, spawn_key=(job_id, it))),
        regions=tuple(default_regions().regions),
    )
    now = utcnow()
    fields = {
        "iteration": it,
        "requested_at": now.isoformat(),
        "deadline_epoch": now.timestamp() + params.run_timeout_s,
    }
    open_regions = sorted(int(k) for k, e in state["regions"].items() if e["status"] == "open")
    added = 0
    for n, index in enumerate(open_regions):
        progress(n / max(1, len(open_regions)), f"region {index}: scoring proposals on the twin")
        added += _next_run(state, index, ctx, params, fields)
    state["iteration"] = it
    grades = {rid: a.grades for rid, a in ctx.answers.items()}
    if not added:
        return _finish(store, job_id, state, params, ctx.base, grades)
    state["phase"] = "waiting for the bench"
    save_state(store, job_id, state)
    return {"stop": False, "runs": added}


def _finish(
    store: Store,
    job_id: int,
    state: JSON,
    params: RefineParams,
    base: dict[int, Weights],
    grades: dict[int, list[float]],
) -> JSON:
    """Store the incumbents as a controller set with every run and grade in provenance."""
    from mpctune.jobs.tune import _responses
    from mpctune.plant import default_regions

    runs = {int(r["id"]): r for r in state["runs"]}
    cset = store.controller_sets.get(params.controller_set_id)
    offline = {int(e["region"]): e for e in cset.regions}
    entries, responses = [], {}
    for index, entry in sorted(offline.items()):
        region_state = state["regions"].get(str(index))
        inc = runs.get(int(region_state["incumbent_run"] or 0)) if region_state else None
        weights = base[index] if inc is None else Weights.from_dict(inc["weights"])
        bench = grades.get(int(inc["id"]), []) if inc else []
        entries.append(
            region_entry(
                index,
                entry["theta"],
                weights,
                score_default=entry.get("score_default"),
                score_tuned=(10.0 - float(np.mean(bench))) if bench else entry.get("score_tuned"),
            )
        )
        region = default_regions().regions[index]
        responses[str(index)] = _responses(region, Weights.default(), weights, None)
    provenance = {
        "refinement_job_id": job_id,
        "from_controller_set_id": params.controller_set_id,
        "cost_model_id": state["cost_model_id"],
        "bench": params.bench,
        "twin": params.twin,
        "trust_factor": params.trust_factor,
        "knobs": list(KNOB_NAMES),
        "plant": params.twin,
        "controller": {"offset_free": False, "offset_free_option": None},
        "job_id": job_id,
        "runs": [
            {
                **{
                    k: r.get(k)
                    for k in (
                        "id",
                        "region",
                        "attempt",
                        "purpose",
                        "knobs",
                        "twin_grade",
                        "predicted",
                        "against",
                        "withdrawn",
                    )
                },
                "bench_grades": grades.get(int(r["id"]), []),
            }
            for r in state["runs"]
        ],
        "incumbents": {k: e.get("incumbent_run") for k, e in state["regions"].items()},
    }
    record = store.controller_sets.add(
        regions=entries,
        provenance=provenance,
        job_id=job_id,
        cost_model_id=int(state["cost_model_id"]),
        responses=responses,
    )
    closed = [e.get("reason") for e in state["regions"].values()]
    state.update(
        phase="finished",
        controller_set_id=record.id,
        stop_reason="; ".join(sorted({str(c) for c in closed if c})) or "no open region",
    )
    save_state(store, job_id, state)
    return result_of(state)


def result_of(state: JSON) -> JSON:
    """The session job's result."""
    improved = sum(
        1 for e in state["regions"].values() if e.get("incumbent_run") != e.get("baseline_run")
    )
    return {
        "stop": True,
        "controller_set_id": state["controller_set_id"],
        "stop_reason": state.get("stop_reason"),
        "runs": len(state["runs"]),
        "regions_changed": improved,
        "iterations": int(state["iteration"]),
        "withdrawn": sum(1 for r in state["runs"] if r.get("withdrawn")),
    }
