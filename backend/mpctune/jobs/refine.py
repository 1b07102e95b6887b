"""The ``refine`` job: a refinement session of a controller set on a test bench.

A session (REST ``POST /refinements``) is a job of kind ``refine``.  Its workflow
(:mod:`mpctune.jobs.refine_flow`) runs *iterations*; each one

1. **proposes** (task ``refine_propose``, :mod:`mpctune.jobs.refine_propose`) one run per
   region still open — first the offline controller itself (the incumbent's own bench run,
   which every candidate is compared with), then the safe knob setting of largest expected
   improvement within the trust region (:mod:`mpctune.refine`);
2. **waits** until the bench has uploaded every run (``POST
   /refinements/{id}/runs/{run}/result``, :func:`receive_result`) and the calibrators have
   graded it, or the run's time is up (the run is then withdrawn).

A region closes at its run budget or when no proposal is expected to improve; when all are
closed the session stores a new controller set (the incumbents) whose provenance lists every
run and every grade.

The state (:func:`mpctune.store.bench_runs.load_state`): ``{"regions": {region: {...}},
"runs": [run, ...], "iteration": k, "phase", "stop_reason", "controller_set_id"}``; a run is
``{"id", "region", "attempt", "knobs", "weights", "purpose", "twin_grade", "twin_std",
"predicted", "expected_improvement", "against", "iteration", "requested_at",
"deadline_epoch", "withdrawn"}``.  Its status is read from the store: ``requested`` (no
upload), ``uploaded`` (the answers it needs are not all in), ``answered``, or ``withdrawn``.
What a run needs (``evidence``): with ``compare`` (the default) a candidate's run is compared
with the incumbent's on the Compare page; with ``grade`` every run is graded on the Grade page;
``both`` asks for both.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from mpctune.errors import ConflictError, InvalidInputError, NotFoundError
from mpctune.jobs.params import N_REGIONS, parse_model
from mpctune.store import JobRecord, Store
from mpctune.store.bench_runs import (
    BenchRunRecord,
    add_bench_run,
    bench_runs,
    load_state,
    trajectory_key,
)
from mpctune.store.campaigns import answer_counts
from mpctune.tuning.knobs import KNOB_NAMES

JSON = dict[str, Any]
KIND = "refine"
RUN_STATUSES = ("requested", "uploaded", "answered", "withdrawn")


class RefineParams(BaseModel):
    """Settings of a refinement session (docs/bench-protocol.md, ``POST /refinements``).

    Attributes
    ----------
    controller_set_id : int
        The offline controller set to refine.
    regions : list of int or None
        Regions to refine; None for every region of the set.
    runs_per_region : int
        Bench runs per region at most, the incumbent's own run included.
    bench : str
        The bench's name (recorded with every run).
    trust_factor : float
        No knob moves a weight by more than this factor from the offline solution.
    twin : str
        The plant that predicts a proposal's response (a name from ``GET /plants``).
    cost_model_id : int or None
        The learned cost; None for the set's own.
    evidence : {"compare", "grade", "both"}
        What the calibrators give on a candidate's bench run: a comparison with the
        incumbent's run, a grade, or both (the incumbent's own run is graded with ``grade``
        and ``both``).
    grade_noise : float
        Assumed noise of one grade [grade points] (the evidence rule and the gap model).
    comparison_noise, min_detectable : float
        Noise of a comparison's pseudo-observation, and the difference a comparison is
        taken to reveal at least [grade points] (:func:`mpctune.refine.comparison_delta`).
    safety_margin : float
        A proposal's twin-predicted grade may be at most this far below the incumbent's.
    tie_to_twin : bool
        When the calibrators see no difference between a candidate's bench run and the
        incumbent's (a tie), take the candidate if the twin predicts it better (default);
        False keeps the incumbent on a tie (:func:`mpctune.refine.beats_incumbent`).
    min_improvement : float
        A region closes when no proposal's expected improvement reaches this [grade points].
    n_candidates : int
        Knob settings the twin scores per proposal.
    run_timeout_s : float
        Longest wait for a run's upload and grade [s]; the run is then withdrawn.
    precondition_s : float
        How long the bench lets the MPC hold the start point before the step [s]; the
        twin predicts the same scenario (:func:`mpctune.sim.step_response`).  0 (default):
        the spec's scenario, the start held open-loop at the design model's inputs.
    seed : int
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    controller_set_id: int = Field(ge=1, le=2**31 - 1)
    regions: list[int] | None = None
    runs_per_region: int = Field(6, ge=1, le=20)
    bench: str = Field("bench", min_length=1, max_length=64)
    trust_factor: float = Field(3.0, gt=1.0, le=10.0)
    twin: str = "wahlstrom"
    cost_model_id: int | None = Field(None, ge=1, le=2**31 - 1)
    evidence: Literal["compare", "grade", "both"] = "compare"
    grade_noise: float = Field(0.4, gt=0.0, le=5.0)
    comparison_noise: float = Field(0.3, gt=0.0, le=5.0)
    min_detectable: float = Field(0.25, ge=0.0, le=5.0)
    safety_margin: float = Field(0.5, ge=0.0, le=10.0)
    tie_to_twin: bool = True
    min_improvement: float = Field(0.05, ge=0.0, le=10.0)
    n_candidates: int = Field(128, ge=4, le=400)
    run_timeout_s: float = Field(3600.0, gt=0.0, le=7 * 86400.0)
    precondition_s: float = Field(0.0, ge=0.0, le=60.0)
    seed: int = Field(0, ge=0, le=2**31 - 1)

    @field_validator("regions")
    @classmethod
    def _regions(cls, regions: list[int] | None) -> list[int] | None:
        if regions is None:
            return None
        bad = [r for r in regions if not 0 <= r < N_REGIONS]
        if not regions or bad or len(set(regions)) != len(regions):
            raise ValueError(f"one or more distinct region indices in 0..{N_REGIONS - 1}")
        return sorted(regions)

    @field_validator("twin")
    @classmethod
    def _twin(cls, twin: str) -> str:
        from mpctune.plant.plantset import NAMED_PLANTS

        if twin not in NAMED_PLANTS:
            raise ValueError(f"one of {sorted(NAMED_PLANTS)}")
        return twin


def parse_params(params: Mapping[str, Any] | None) -> RefineParams:
    """Validated :class:`RefineParams` (InvalidInputError naming each bad field)."""
    return parse_model(RefineParams, params)


def _check_references(store: Store, params: RefineParams) -> None:
    try:
        cset = store.controller_sets.get(params.controller_set_id)
    except NotFoundError:
        raise InvalidInputError(
            f"params.controller_set_id: controller set {params.controller_set_id} not found"
        ) from None
    have = {int(e["region"]) for e in cset.regions}
    missing = sorted(set(params.regions or have) - have)
    if missing:
        raise InvalidInputError(f"params.regions: the controller set has no regions {missing}")
    model_id = params.cost_model_id or cset.cost_model_id
    if model_id is None:
        raise ConflictError("the controller set names no cost model: give params.cost_model_id")
    try:
        store.cost_models.get(model_id)
    except NotFoundError:
        raise InvalidInputError(f"params.cost_model_id: cost model {model_id} not found") from None


def submit_refinement(
    store: Store,
    *,
    params: Mapping[str, Any] | None,
    submitted_by: int | None,
    system_url: str | None = None,
    client_key: str | None = None,
) -> JobRecord:
    """Validate, record and enqueue a refinement session (it runs in a worker).

    Idempotent by ``client_key``.

    Raises
    ------
    InvalidInputError
        Bad params, or a controller set / cost model that does not exist.
    ConflictError, QuotaExceededError
        As :func:`mpctune.jobs.service.submit_job`.
    """
    from mpctune.jobs.admission import Quotas, check_open_jobs
    from mpctune.jobs.service import record_and_enqueue

    parsed = parse_params(params)
    if client_key is None or store.jobs.by_client_key(submitted_by, client_key) is None:
        _check_references(store, parsed)
        check_open_jobs(store, submitted_by, Quotas.from_environment())
    return record_and_enqueue(
        store,
        kind=KIND,
        params=parsed.model_dump(mode="json"),
        submitted_by=submitted_by,
        system_url=system_url,
        client_key=client_key,
    )


# ---------------------------------------------------------------- reads (API and workflow)


def refine_job(store: Store, job_id: int) -> JobRecord:
    """The session's job (NotFoundError if it is not a refinement session)."""
    job = store.jobs.get(job_id)
    if job.kind != KIND:
        raise NotFoundError(f"job {job_id} is not a refinement session")
    return job


@dataclass(frozen=True)
class RunAnswers:
    """What the calibrators said about one run's bench response.

    Attributes
    ----------
    grades : list of float
        Its grades.
    preferred : int
        Comparisons with the run it was compared against that preferred it, minus those
        that preferred the other.
    compared : int
        Comparisons with that run (ties included).
    """

    grades: list[float]
    preferred: int = 0
    compared: int = 0


def run_answers(
    store: Store, runs: list[JSON], uploads: Mapping[int, BenchRunRecord]
) -> dict[int, RunAnswers]:
    """``{run id: RunAnswers}`` of the runs with an upload."""
    tid = {run: u.trajectory_id for run, u in uploads.items()}
    answers = answer_counts(store, list(tid.values()))
    grades: dict[int, list[float]] = {}
    for t, grade, _, _ in answers.grades:
        grades.setdefault(t, []).append(grade)
    against = {int(r["id"]): r.get("against") for r in runs}
    out: dict[int, RunAnswers] = {}
    for run, mine in tid.items():
        other = against.get(run)
        theirs = tid.get(int(other)) if other is not None else None
        preferred = compared = 0
        for a, b, outcome, _, _ in answers.comparisons:
            if theirs is None or {a, b} != {mine, theirs}:
                continue
            compared += 1
            if outcome in ("a", "b"):
                preferred += 1 if (a if outcome == "a" else b) == mine else -1
        out[run] = RunAnswers(grades.get(mine, []), preferred, compared)
    return out


def wants(params: RefineParams, run: JSON) -> tuple[bool, bool]:
    """Whether a run needs (a grade, a comparison) before it counts as answered."""
    candidate = run.get("against") is not None
    grade = params.evidence in ("grade", "both")
    return grade, candidate and params.evidence in ("compare", "both")


def run_status(
    params: RefineParams,
    run: JSON,
    uploads: Mapping[int, BenchRunRecord],
    answers: Mapping[int, RunAnswers],
    *,
    finished: bool = False,
) -> str:
    """``requested``, ``uploaded``, ``answered`` or ``withdrawn`` (a run without an upload
    when its time ran out or the session ``finished``)."""
    rid = int(run["id"])
    if rid not in uploads:
        return "withdrawn" if run.get("withdrawn") or finished else "requested"
    got = answers.get(rid, RunAnswers([]))
    grade, compare = wants(params, run)
    done = (not grade or bool(got.grades)) and (not compare or got.compared > 0)
    return "answered" if done else "uploaded"


def run_request(params: RefineParams, job_id: int, run: JSON, status: str, upload: Any) -> JSON:
    """The run request a bench reads (docs/bench-protocol.md), with its status and upload."""
    from mpctune.mpc import Weights
    from mpctune.plant import default_regions
    from mpctune.refine.requests import run_request_controller

    region = default_regions().regions[int(run["region"])]
    weights = Weights.from_dict(run["weights"])
    body = run_request_controller(region, weights, precondition_s=params.precondition_s)
    return {
        "id": int(run["id"]),
        "session_id": job_id,
        "region": int(run["region"]),
        "attempt": int(run["attempt"]),
        "status": status,
        "purpose": run.get("purpose"),
        "knobs": run.get("knobs"),
        "twin_grade": run.get("twin_grade"),
        "predicted_bench_grade": run.get("predicted"),
        "expected_improvement": run.get("expected_improvement"),
        "against_run": run.get("against"),
        "requested_at": run.get("requested_at"),
        "trajectory_id": None if upload is None else upload.trajectory_id,
        **body,
    }


def session_runs(store: Store, job_id: int, status: str | None = None) -> list[JSON]:
    """The session's run requests (optionally only those of one status), by id."""
    if status is not None and status not in RUN_STATUSES:
        raise InvalidInputError(f"status: one of {list(RUN_STATUSES)}, got {status!r}")
    state = load_state(store, job_id) or {}
    job = refine_job(store, job_id)
    params = RefineParams.model_validate(job.params)
    uploads = {u.run_id: u for u in bench_runs(store, job_id)}
    answers = run_answers(store, state.get("runs") or [], uploads)
    out = []
    for run in state.get("runs") or []:
        s = run_status(params, run, uploads, answers, finished=job.status.is_terminal)
        if status is None or s == status:
            out.append(run_request(params, job_id, run, s, uploads.get(int(run["id"]))))
    return out


def refine_status(store: Store, job: JobRecord) -> JSON:
    """What ``GET /refinements/{id}`` shows: the job, its phase, per-region incumbents and
    runs (each with its bench grades), the result set once finished."""
    state = load_state(store, job.id) or {}
    params = RefineParams.model_validate(job.params)
    uploads = {u.run_id: u for u in bench_runs(store, job.id)}
    runs = list(state.get("runs") or [])
    answers = run_answers(store, runs, uploads)
    grades = {rid: a.grades for rid, a in answers.items()}
    counts = dict.fromkeys(RUN_STATUSES, 0)
    for run in runs:
        counts[run_status(params, run, uploads, answers, finished=job.status.is_terminal)] += 1
    regions = []
    for key, entry in sorted((state.get("regions") or {}).items(), key=lambda kv: int(kv[0])):
        mine = [r for r in runs if int(r["region"]) == int(key)]
        inc = entry.get("incumbent_run")
        regions.append(
            {
                "region": int(key),
                "runs": len(mine),
                "budget": params.runs_per_region,
                "incumbent_run": inc,
                "incumbent_bench_grade": _mean(grades.get(int(inc), [])) if inc else None,
                "offline_bench_grade": _mean(grades.get(int(entry.get("baseline_run") or 0), [])),
                "status": entry.get("status", "open"),
                "reason": entry.get("reason"),
            }
        )
    return {
        "job": job,
        "phase": str(state.get("phase", "queued")),
        "iteration": int(state.get("iteration", 0)),
        "bench": params.bench,
        "controller_set_id": params.controller_set_id,
        "knob_names": list(KNOB_NAMES),
        "runs_by_status": counts,
        "bench_grades": sum(len(a.grades) for a in answers.values()),
        "bench_comparisons": sum(a.compared for a in answers.values()),
        "regions": regions,
        "result_controller_set_id": state.get("controller_set_id"),
        "stop_reason": state.get("stop_reason"),
    }


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


# ---------------------------------------------------------------- uploads (API writes)


def _digest(series: Any) -> str:
    """A digest of an upload's content (not its encoding: a re-serialised retry matches)."""
    h = hashlib.sha256()
    for a in (series.t, series.p_im, series.egr_rate):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    if series.u is not None:
        h.update(np.ascontiguousarray(series.u, dtype=np.float64).tobytes())
    return h.hexdigest()


def receive_result(
    store: Store,
    *,
    job_id: int,
    run_id: int,
    content_type: str,
    body: bytes,
    uploaded_by: int | None,
) -> tuple[BenchRunRecord, bool, JSON]:
    """Check, resample and store a bench's result of one run; ``(record, created, run)``.

    Raises
    ------
    NotFoundError
        No such session, or the run is not in it.
    ConflictError
        The session has finished, the run was withdrawn, or it has a different result.
    InvalidInputError
        A malformed log or one that does not match the request (docs/bench-protocol.md).
    """
    from mpctune.features import EXTENDED
    from mpctune.plant import default_regions
    from mpctune.refine.measured import measured_response
    from mpctune.refine.upload import parse_upload
    from mpctune.store import TrajectoryIn, TrajectorySource

    job = refine_job(store, job_id)
    state = load_state(store, job_id) or {}
    run = next((r for r in state.get("runs") or [] if int(r["id"]) == run_id), None)
    if run is None:
        raise NotFoundError(f"run {run_id} is not in refinement session {job_id}")
    series = parse_upload(content_type, body)
    digest = _digest(series)
    existing = next((u for u in bench_runs(store, job_id) if u.run_id == run_id), None)
    if existing is not None and existing.sha256 == digest:
        return existing, False, run
    if job.status.is_terminal:
        raise ConflictError(f"refinement session {job_id} has finished ({job.status.value})")
    if run.get("withdrawn") and existing is None:
        raise ConflictError(f"run {run_id} was withdrawn (its time was up); it takes no result")
    region = default_regions().regions[int(run["region"])]
    from mpctune.sim.scenario import START_OFFSET

    reference = np.asarray(region.reference, dtype=np.float64)
    measured = measured_response(
        series, reference=reference, start_reference=reference + START_OFFSET
    )
    item = TrajectoryIn(
        region=int(run["region"]),
        source=TrajectorySource.BENCH,
        t=measured.t,
        y_norm=measured.y_norm,
        y_phys=measured.y_phys,
        reference=measured.reference,
        y0=measured.y0,
        feature_set=EXTENDED.name,
        feature_version=EXTENDED.version,
        features=measured.features,
        u=measured.u,
        weights=dict(run["weights"]),
        key=trajectory_key(job_id, run_id),
        job_id=job_id,
    )
    meta = {
        "region": int(run["region"]),
        "attempt": int(run["attempt"]),
        "samples": len(series.t),
        "noise_std": series.noise_std,
        "content_type": content_type.split(";")[0].strip(),
        # the resampled log before denoising, normalised like y_norm: the pages draw it
        # behind the denoised response the features were measured on
        "y_measured_norm": [
            [round(float(v), 5) for v in column]
            for column in (
                (measured.y_measured - measured.y0) / (measured.reference - measured.y0)
            ).T
        ],
    }
    grade, _ = wants(RefineParams.model_validate(job.params), run)
    record, created = add_bench_run(
        store,
        grade_first=grade,
        session_id=job_id,
        run_id=run_id,
        item=item,
        sha256=digest,
        bench=series.bench,
        uploaded_by=uploaded_by,
        meta=meta,
    )
    return record, created, run
