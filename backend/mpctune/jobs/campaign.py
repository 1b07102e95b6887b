"""The ``campaign`` job: rounds of train → tune → propose → the calibrators answer.

A campaign is a job of kind ``campaign`` submitted with :func:`submit_campaign` (REST:
``POST /campaigns``).  Its workflow (:mod:`mpctune.jobs.campaign_flow`) runs round after
round:

1. **train**: a child ``train`` job on every stored grade and comparison (model name
   ``campaign-<job id>``);
2. **tune**: a child ``tune`` job of the campaign's regions against that model;
3. **propose** (task ``campaign_propose``, :func:`propose_task`): the tuned result, the
   search path and local alternatives of each region are simulated and scored by the
   ensemble (:func:`mpctune.campaign.region_candidates`); the stopping rule is checked
   (budget, rounds, no more improvement, agreement); otherwise
   :func:`mpctune.campaign.propose_round` chooses the round's items, which are stored as
   trajectories first in line for the Grade and Compare pages
   (:func:`mpctune.store.campaigns.add_round_items`);
4. **wait** until every item is answered, the grade budget is spent or the round's time
   is up; then the next round.

When the rule stops it, the campaign delivers per region the pessimistic pick among the
last candidates and the responses shown (:func:`mpctune.campaign.deliver`), with how sure
the model is of it, as a controller set of its own.

Durable: child jobs are submitted under client keys ``campaign-<job>-r<round>-<kind>``
(submitting again returns the same job), items under trajectory keys
``campaign<job>:r<round>:<region>:<candidate>`` with a seeded, repeatable plan, and the
state (:func:`mpctune.store.campaigns.load_state`) records each round's items once: a worker
killed at any point resumes the round without losing or duplicating an item.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ConfigDict, Field, StrictBool, field_validator

from mpctune.jobs.params import (
    N_REGIONS,
    TrainParams,
    TuneParams,
    check_plant_set,
    parse_model,
)
from mpctune.store import JobRecord, Store
from mpctune.store.campaigns import answer_counts, load_state

if TYPE_CHECKING:
    from mpctune.campaign import EvidenceConfig

JSON = dict[str, Any]
KIND = "campaign"


class CampaignParams(BaseModel):
    """Settings of a campaign (docs/api.md, ``POST /campaigns``).

    Attributes
    ----------
    rounds : int
        Feedback rounds at most (a final train and tune follow the last one).
    budget : int
        Answers (grades + comparisons) the campaign may ask for in all.
    regions : list of int or None
        Regions to tune; None for all twelve.
    n_initial, iterations, n_restarts : int
        Each round's tuning budget per region (the names of :class:`mpctune.tuning.Preset`).
    ensemble : int
        Cost-model ensemble members (≥ 2: the spread is what the round resolves).
    use_synthetic : bool
        Whether label synthesis joins the human grades in training.
    rater_effects : bool
        Whether each round's training fits every calibrator's bias, scale and noise.
    n_local : int
        Local alternatives per region around the tuned result.
    round_timeout_s : float
        Longest wait for a round's answers [s]; the round closes with what arrived.
    min_gain, patience, agreement_std, agreement_accuracy : float, int, float, float
        The stopping rule (:class:`mpctune.campaign.StoppingRule`).
    model_error : float or None
        τ [grade points]: the model's error beyond its ensemble spread, with which the
        delivery and the champions weigh the calibrators' answers against the model
        (:class:`mpctune.campaign.EvidenceConfig`; None for its default).
    seed : int
        Root seed of the rounds' training, tuning and proposals.
    plant_set : str or dict or None
        Plants each round's tuning scores candidates on (as a tune job's ``plant_set``:
        a name from ``GET /plants`` or a set's JSON form); None for the design model.
        Calibrators still grade design-model responses; a candidate the set scores worse
        than the round's tuned result is neither shown nor delivered.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    rounds: int = Field(3, ge=1, le=20)
    budget: int = Field(60, ge=1, le=5000)
    regions: list[int] | None = None
    n_initial: int = Field(10, ge=1, le=500)
    iterations: int = Field(15, ge=0, le=2000)
    n_restarts: int = Field(1, ge=1, le=8)
    ensemble: int = Field(3, ge=2, le=20)
    use_synthetic: StrictBool = True
    rater_effects: StrictBool = True
    n_local: int = Field(4, ge=0, le=20)
    round_timeout_s: float = Field(3600.0, gt=0.0, le=7 * 86400.0)
    min_gain: float = Field(0.05, ge=0.0)
    patience: int = Field(2, ge=1, le=20)
    agreement_std: float = Field(0.15, ge=0.0)
    agreement_accuracy: float = Field(0.9, ge=0.0, le=1.0)
    model_error: float | None = Field(None, ge=0.0, le=5.0)
    seed: int = Field(0, ge=0)
    plant_set: str | dict[str, Any] | None = None

    @field_validator("plant_set")
    @classmethod
    def _plant_set(cls, value: str | dict[str, Any] | None) -> str | dict[str, Any] | None:
        return check_plant_set(value)

    def resolved_plant_set(self) -> Any:
        """The :class:`~mpctune.plant.plantset.PlantSet` of the rounds, or None."""
        from mpctune.plant.plantset import plant_set

        return None if self.plant_set is None else plant_set(self.plant_set)

    @field_validator("regions")
    @classmethod
    def _regions(cls, regions: list[int] | None) -> list[int] | None:
        if regions is None:
            return None
        bad = [r for r in regions if not 0 <= r < N_REGIONS]
        if not regions or bad or len(set(regions)) != len(regions):
            raise ValueError(f"one or more distinct region indices in 0..{N_REGIONS - 1}")
        return sorted(regions)

    def evidence(self) -> EvidenceConfig:
        """How the rounds weigh the answers about shown responses against the model."""
        from mpctune.campaign import EvidenceConfig  # the numerical core loads torch

        if self.model_error is None:
            return EvidenceConfig()
        return EvidenceConfig(model_error=self.model_error)

    def region_indices(self) -> list[int]:
        """The campaign's regions, sorted."""
        return list(range(N_REGIONS)) if self.regions is None else list(self.regions)

    def train_params(self, job_id: int, round: int) -> TrainParams:
        """The child train job of ``round``."""
        return TrainParams(
            cost_model_name=f"campaign-{job_id}",
            ensemble=self.ensemble,
            seed=self.seed + round,
            use_synthetic=self.use_synthetic,
            rater_effects=self.rater_effects,
            # Every answer is spent to train; the round's check is the previous model's
            # accuracy on the new comparisons, made before it trained on them.
            test_fraction=0.0,
        )

    def tune_params(self, cost_model_id: int | None, round: int) -> TuneParams:
        """The child tune job of ``round`` (against ``cost_model_id``)."""
        return TuneParams(
            cost_model_id=cost_model_id,
            regions=self.regions,
            n_initial=self.n_initial,
            iterations=self.iterations,
            n_restarts=self.n_restarts,
            seed=self.seed + round,
            plant_set=self.plant_set,
        )

    def items_for_round(self, round: int, answered: int) -> int:
        """Items of ``round``: what is left of the budget over the rounds left (≥ 1)."""
        left = max(0, self.budget - answered)
        return max(1, math.ceil(left / max(1, self.rounds - round + 1))) if left else 0


def parse_params(params: Mapping[str, Any] | None) -> CampaignParams:
    """Validated :class:`CampaignParams` (InvalidInputError naming each bad field)."""
    return parse_model(CampaignParams, params)


def submit_campaign(
    store: Store,
    *,
    params: Mapping[str, Any] | None,
    submitted_by: int | None,
    system_url: str | None = None,
    client_key: str | None = None,
) -> JobRecord:
    """Validate, admit, record and enqueue a campaign (it runs in a worker).

    Admitted like its first round's jobs: enough labels to train on, a tune within the
    per-job size limit, and room in the open-job quotas.  Idempotent by ``client_key``.

    Raises
    ------
    InvalidInputError, ConflictError, QuotaExceededError
        As :func:`mpctune.jobs.service.submit_job`.
    """
    from mpctune.jobs.admission import Quotas, check_quotas, check_references
    from mpctune.jobs.params import JobKind
    from mpctune.jobs.service import record_and_enqueue

    parsed = parse_params(params)
    if client_key is None or store.jobs.by_client_key(submitted_by, client_key) is None:
        check_references(store, JobKind.TRAIN, parsed.train_params(0, 1))
        tune = parsed.tune_params(None, 1)
        check_quotas(store, JobKind.TUNE, tune, submitted_by, Quotas.from_environment())
    return record_and_enqueue(
        store,
        kind=KIND,
        params=parsed.model_dump(mode="json"),
        submitted_by=submitted_by,
        system_url=system_url,
        client_key=client_key,
    )


# ---------------------------------------------------------------- status (API reads)


def answered_items(store: Store, items: list[JSON]) -> list[bool]:
    """Per item of a round, whether it is answered.

    A grade item is answered by a human grade of its response, a compare item by a
    comparison with its response on one side (the Compare page pairs within a region).
    """
    answers = answer_counts(store, [int(i["trajectory_id"]) for i in items])
    used: dict[tuple[int, str], int] = {}
    out = []
    for item in items:
        tid, kind = int(item["trajectory_id"]), str(item["kind"])
        have = answers.graded(tid) if kind == "grade" else answers.compared(tid)
        done = used.get((tid, kind), 0) < have
        if done:
            used[(tid, kind)] = used.get((tid, kind), 0) + 1
        out.append(done)
    return out


def round_answers(store: Store, items: list[JSON]) -> tuple[int, dict[int, int]]:
    """Answered items of a round, in all and per region."""
    per_region: dict[int, int] = {}
    for item, done in zip(items, answered_items(store, items), strict=True):
        if done:
            per_region[int(item["region"])] = per_region.get(int(item["region"]), 0) + 1
    return sum(per_region.values()), per_region


def _region_rows(store: Store, current: JSON | None) -> list[JSON]:
    if current is None:
        return []
    items = current.get("items") or []
    _, answered = round_answers(store, items)
    rows = []
    for entry in current.get("regions") or []:
        region = int(entry["region"])
        wanted = sum(1 for i in items if int(i["region"]) == region)
        got = answered.get(region, 0)
        if current.get("final"):
            status = "delivered"
        elif not wanted:
            status = "no items this round"
        elif got >= wanted:
            status = "answered"
        else:
            status = f"waiting for {wanted - got} of {wanted}"
        rows.append({**entry, "items": wanted, "answered": got, "status": status})
    return rows


def campaign_status(store: Store, job: JobRecord) -> JSON:
    """What ``GET /campaigns/{id}`` shows: the job, its rounds, the current round's items
    still wanted and received, and per region the result and how sure it is."""
    state = load_state(store, job.id) or {"rounds": []}
    rounds: list[JSON] = list(state.get("rounds") or [])
    current = rounds[-1] if rounds else None
    history, total = [], 0
    for r in rounds:
        n, _ = round_answers(store, r.get("items") or [])
        total += n
        means = [float(e["mean"]) for e in r.get("regions") or []]
        history.append(
            {
                "round": int(r["round"]),
                "phase": str(r.get("phase", "")),
                "train_job_id": r.get("train_job_id"),
                "tune_job_id": r.get("tune_job_id"),
                "cost_model_id": r.get("cost_model_id"),
                "items": len(r.get("items") or []),
                "answered": n,
                "delivered_mean": sum(means) / len(means) if means else None,
                "final": bool(r.get("final")),
            }
        )
    wanted = {"grade": 0, "compare": 0}
    received_now = 0
    if current is not None and not current.get("final"):
        items = current.get("items") or []
        for item, done in zip(items, answered_items(store, items), strict=True):
            received_now += done
            wanted[str(item["kind"])] += not done
    params = CampaignParams.model_validate(job.params)
    return {
        "job": job,
        "round": 0 if current is None else int(current["round"]),
        "phase": "queued" if current is None else str(current.get("phase", "")),
        "rounds": params.rounds,
        "budget": params.budget,
        "answers": total,
        "grades_wanted": wanted["grade"] + wanted["compare"],
        "grades_received": received_now,
        "wanted_on_grade_page": wanted["grade"],
        "wanted_on_compare_page": wanted["compare"],
        "stop_reason": state.get("stop_reason"),
        "controller_set_id": state.get("controller_set_id"),
        "regions": _region_rows(store, current),
        "history": history,
    }
