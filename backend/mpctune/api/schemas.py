"""Request and response bodies of the REST API (docs/api.md), as pydantic models."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, computed_field

from mpctune.conventions import GRADE_MAX, GRADE_MIN

#: Largest id accepted anywhere (the databases' 32-bit INTEGER); larger is a 422, not a 500.
MAX_ID = 2_147_483_647
RoleName = Literal["calibrator", "engineer", "admin"]
JobStatusName = Literal["queued", "running", "succeeded", "failed", "cancelled"]
JobKindName = Literal["generate", "train", "tune", "validate"]
#: A client's idempotency key: 1–64 characters, no control characters (PostgreSQL text
#: cannot hold NUL, and keys end up in CSV exports).
ClientKey = Annotated[
    str,
    Field(
        min_length=1,
        max_length=64,
        pattern=r"^[^\x00-\x1f\x7f]+$",
        description="Idempotency key chosen by the client (no control characters).",
    ),
]


class _Body(BaseModel):
    # Strict: a JSON true is not a grade, "12" is not an id (no silent coercion).
    model_config = ConfigDict(extra="forbid", strict=True)


class FieldError(BaseModel):
    """One invalid input field and why."""

    field: str
    message: str


class ErrorBody(BaseModel):
    """Every error response: a short code and a readable message (and fields for 422)."""

    error: str
    detail: str
    fields: list[FieldError] | None = None


class Health(BaseModel):
    status: Literal["ok"]
    database: Literal["sqlite", "postgresql"]


class Me(BaseModel):
    id: int
    name: str
    role: RoleName


class UserIn(_Body):
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    role: RoleName


class UserCreated(Me):
    token: str = Field(description="Bearer token; shown only in this response.")


class UserOut(Me):
    disabled: bool = Field(description="A disabled user's token is refused (401).")
    created_at: datetime


class UserPatch(_Body):
    """A role change and/or disabling (or re-enabling) a user; omitted fields stay."""

    role: RoleName | None = None
    disabled: bool | None = Field(default=None, strict=True)


class Series(BaseModel):
    t: list[float] = Field(description="Time [s], shape (n,).")
    y1: list[float] = Field(description="Normalised boost pressure [-] (0 start, 1 reference).")
    y2: list[float] = Field(description="Normalised EGR rate [-].")
    y1_phys: list[float] = Field(description="Intake manifold pressure [Pa].")
    y2_phys: list[float] = Field(description="EGR rate [-].")
    r_phys: list[float] = Field(description="Reference (p_im [Pa], F_egr [-]).")
    y0_phys: list[float] = Field(description="Outputs at the start of the step.")
    u: list[list[float]] | None = Field(description="Inputs [% open]: [thr, egr, vgt], each (n,).")
    y1_measured: list[float] | None = Field(
        None,
        description="Bench runs only: the measured boost as logged (resampled, not denoised), "
        "normalised like y1; y1 is its denoised version, which the features describe.",
    )
    y2_measured: list[float] | None = Field(
        None, description="Bench runs only: the measured EGR rate, like y1_measured."
    )


class FeatureValues(BaseModel):
    names: list[str]
    values: list[float]
    units: list[str]


class Progress(BaseModel):
    graded_by_me: int
    graded_total: int
    needed_for_model: int


class SettlingBand(BaseModel):
    """The band the settling-time and steady-state-error features were measured against."""

    output: str = Field(description="y1 (boost) or y2 (EGR rate).")
    centre: float = Field(description="Band centre = final value y_ss [normalised].")
    half_width: float = Field(description="Band half-width [normalised] (0.01 = 1 % of step).")
    tail_start: float = Field(description="Start of the tail averaged for y_ss [s].")
    steady_state_error: float = Field(description="100·DZ(|1 − y_ss|) [% of the step].")


class Item(BaseModel):
    trajectory_id: int
    region: int
    source: Literal["closed_loop", "synthetic", "bench"]
    probe: bool
    series: Series
    features: FeatureValues
    progress: Progress
    settling: list[SettlingBand] | None = Field(
        default=None, description="Per output (y1, y2): the feature code's settling band."
    )


class Pair(BaseModel):
    a: Item
    b: Item


class LabelIn(_Body):
    trajectory_id: int = Field(ge=1, le=MAX_ID)
    grade: float = Field(ge=GRADE_MIN, le=GRADE_MAX, allow_inf_nan=False)
    client_key: ClientKey
    time_taken_ms: int | None = Field(default=None, ge=0, le=86_400_000)


class Label(BaseModel):
    id: int
    trajectory_id: int
    user_id: int | None
    grade: float
    kind: Literal["human", "synthetic"]
    client_key: str
    time_taken_ms: int | None
    created_at: datetime


class SkipIn(_Body):
    trajectory_id: int = Field(ge=1, le=MAX_ID)


class ComparisonIn(_Body):
    """A preference between two *different* trajectories (``a_id == b_id`` is a 422)."""

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        # JSON Schema cannot compare two fields; the rule is stated for clients and tools.
        json_schema_extra={"x-constraints": ["a_id != b_id"]},
    )

    a_id: int = Field(ge=1, le=MAX_ID)
    b_id: int = Field(ge=1, le=MAX_ID)
    outcome: Literal["a", "b", "tie"]
    client_key: ClientKey
    verdicts: dict[Literal["boost", "egr"], Literal["a", "b", "tie"]] | None = Field(
        default=None, description="Per output, which side is better (outcome = overall)."
    )


class ComparisonOut(BaseModel):
    id: int
    a_id: int
    b_id: int
    user_id: int | None
    outcome: Literal["a", "b", "tie"]
    client_key: str
    created_at: datetime
    verdicts: dict[str, str] | None = Field(
        default=None, description="Per output (boost, egr): a, b or tie; null if not given."
    )


class JobIn(_Body):
    """A job to queue; ``params`` per kind (docs/api.md); a validate job names its set."""

    model_config = ConfigDict(
        extra="forbid",
        strict=True,
        json_schema_extra={
            "if": {"properties": {"kind": {"const": "validate"}}, "required": ["kind"]},
            "then": {
                "required": ["params"],
                "properties": {
                    "params": {
                        "required": ["controller_set_id"],
                        "properties": {
                            "controller_set_id": {
                                "type": "integer",
                                "minimum": 1,
                                "maximum": MAX_ID,
                            }
                        },
                    }
                },
            },
        },
    )

    kind: JobKindName
    params: dict[str, Any] = Field(default_factory=dict)
    client_key: ClientKey | None = Field(
        default=None,
        description="Idempotency key: a retry with the same key returns the same job "
        "(same kind and params required, else 409).",
    )


class Job(BaseModel):
    id: int
    kind: str
    params: dict[str, Any]
    status: JobStatusName
    progress: float
    message: str
    error: str | None
    result: dict[str, Any] | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    submitted_by: int | None
    client_key: str | None = None
    cancel_requested: bool = False
    cancelled_by: int | None = None


class CostModelSummary(BaseModel):
    id: int
    name: str
    version: int
    feature_set: str
    metrics: dict[str, Any]
    created_at: datetime
    n_labels: int


class Predictions(BaseModel):
    given: list[float]
    predicted: list[float]
    split: list[str]


class Rater(BaseModel):
    user_id: int | None
    name: str
    n_labels: int
    self_consistency: float | None


class CostModelDetail(CostModelSummary):
    provenance: dict[str, Any]
    predictions: Predictions
    raters: list[Rater]
    agreement: dict[str, Any]


class Eigenvalues(BaseModel):
    P: list[float]
    Q: list[float]
    R: list[float]


class RegionController(BaseModel):
    region: int
    theta: list[float]
    P: list[list[float]]
    Q: list[list[float]]
    R: list[list[float]]
    eigenvalues: Eigenvalues
    score_default: float | None
    score_tuned: float | None


class ControllerProvenance(BaseModel):
    model_config = ConfigDict(extra="allow")

    cost_model_id: int | None = None
    plant: str | None = None
    seed: int | None = None
    preset: str | None = None


class ControllerSummary(BaseModel):
    id: int
    created_at: datetime
    job_id: int | None
    cost_model_id: int | None
    provenance: ControllerProvenance
    n_regions: int
    validated: bool
    fit_to_deploy: bool | None = Field(
        default=None, description="The latest validation's verdict (None: no verdict yet)."
    )


class Verdict(BaseModel):
    """Whether a validated set is fit to deploy (rules in docs/api.md, Validations)."""

    fit_to_deploy: bool | None = Field(
        description="False: not fit to deploy; None: not validated on the higher-fidelity plant."
    )
    reasons: list[str] = Field(description="One per finding, naming plant, region and measure.")
    complete: bool = Field(description="All twelve regions and the EUDC were checked.")
    plant: str = Field(description="The plant the verdict looks at (the higher-fidelity one).")
    rule: dict[str, Any] = Field(description="Margins and flag kinds the verdict applied.")


class ValidationSummary(BaseModel):
    id: int
    controller_set_id: int
    job_id: int | None
    created_at: datetime
    plants: list[str]
    legacy: bool = Field(description="Migrated from the old single slot (no baseline).")
    fit_to_deploy: bool | None
    reasons: list[str]


class ValidationDetail(ValidationSummary):
    verdict: Verdict | None
    regions: list[int]
    eudc: bool
    weight_sets: list[str] = Field(description="tuned, default and previous (if any).")
    cost_model_id: int | None
    previous_controller_set_id: int | None
    features: dict[str, Any] = Field(description="Feature set label, names, units.")
    per_plant: dict[str, Any] = Field(
        description="Per plant: regions → weight set → features, flags, grade; EUDC tracking."
    )
    notes: list[str]
    series: dict[str, Any] | None = Field(
        default=None, description="Plot series (with include_series=true only)."
    )


class ControllerDetail(BaseModel):
    id: int
    created_at: datetime
    provenance: ControllerProvenance
    regions: list[RegionController]
    validation: dict[str, Any] | None = Field(
        description="The old single-slot drive-cycle validation (old rows), without series."
    )
    verdict: Verdict | None = Field(description="The latest validation's verdict.")
    latest_validation: ValidationDetail | None = Field(
        description="The latest validation's figures (without series)."
    )
    validations: list[ValidationSummary] = Field(description="Every validation, newest first.")


class Outputs(BaseModel):
    y1: list[float] = Field(description="Normalised boost [-].")
    y2: list[float] = Field(description="Normalised EGR rate [-].")
    y1_phys: list[float] | None = Field(default=None, description="p_im [Pa].")
    y2_phys: list[float] | None = Field(default=None, description="F_egr [-].")


class Responses(BaseModel):
    region: int
    t: list[float]
    reference: list[float] | None = Field(default=None, description="(p_im [Pa], F_egr [-]).")
    default: Outputs
    tuned: Outputs
    previous: Outputs | None = Field(default=None, description="The previous set's, if compared.")
    plant: str = "airpath4"
    validation_id: int | None = Field(
        default=None, description="The validation the responses come from (None: the tune job)."
    )
    regions: list[int] = Field(default_factory=list, description="Regions stored for this plant.")


class Cycle(BaseModel):
    t: list[float]
    boost: list[float]
    boost_ref: list[float]
    egr: list[float]
    egr_ref: list[float]
    tracking: dict[str, Any]
    plant: str | None = None
    validation_id: int | None = None
    default: dict[str, Any] | None = Field(
        default=None, description="Default weights' run: boost [kPa], egr [-], tracking."
    )


class PlantOut(BaseModel):
    name: str
    base: str = Field(description="Model simulated: airpath4 or wahlstrom.")
    description: str
    spec: dict[str, Any] = Field(description="Lags, delays [s] and parameter scales.")


class PlantSetOut(BaseModel):
    name: str
    plants: list[str]
    aggregate: Literal["mean", "worst", "quantile"]
    quantile: float
    guard: bool = Field(
        description="No plant worse than the default weights: a candidate's excess over them "
        "on any plant is added to its cost."
    )
    description: str


class Plants(BaseModel):
    plants: list[PlantOut]
    plant_sets: list[PlantSetOut]
    validation_default: list[str] = Field(description="Plants a validate job uses by default.")
    higher_fidelity: str = Field(description="The plant the deploy verdict looks at.")


class WorkerOut(BaseModel):
    """A job worker as last heard of (``alive``: a heartbeat within the stale time)."""

    executor_id: str
    hostname: str
    pid: int
    started_at: datetime
    last_seen: datetime
    alive: bool
    claimed_by: str | None = Field(description="Worker taking over this one's jobs, if any.")
    ready_at: datetime | None = Field(
        default=None, description="When it finished warming up (compiling kernels); null before."
    )

    @computed_field  # type: ignore[prop-decorator]
    @property
    def state(self) -> Literal["warming up", "ready", "offline"]:
        """``warming up`` (alive, still compiling), ``ready`` (takes jobs) or ``offline``."""
        if not self.alive:
            return "offline"
        return "ready" if self.ready_at is not None else "warming up"


class CampaignIn(_Body):
    """A feedback campaign to run: rounds of train → tune → propose → calibrators answer
    (``params`` per docs/api.md: rounds, budget, regions, tuning budget, stopping rule)."""

    params: dict[str, Any] = Field(default_factory=dict)
    client_key: ClientKey | None = Field(
        default=None, description="Idempotency key: a retry returns the same campaign."
    )


class CampaignRegion(BaseModel):
    """One region of a campaign's current round: its result and how sure the model is."""

    region: int
    status: str = Field(description="delivered, answered, waiting for n of m, or no items.")
    items: int = Field(description="Items of this region in the current round.")
    answered: int
    source: str = Field(description="Where the region's current result comes from.")
    mean: float = Field(description="Predicted grade of the current result (0–10).")
    std: float = Field(description="Ensemble spread of that prediction [grade points].")
    confidence: float = Field(description="Probability it beats the best other option.")
    allocated: int = 0
    need: float | None = None


class CampaignRound(BaseModel):
    """One round of a campaign, as recorded."""

    round: int
    phase: str
    train_job_id: int | None = None
    tune_job_id: int | None = None
    cost_model_id: int | None = None
    items: int
    answered: int
    delivered_mean: float | None = Field(description="Mean predicted grade over regions.")
    final: bool


class Campaign(BaseModel):
    """A campaign: its job, the current round, answers still wanted, per-region status."""

    job: Job
    round: int = Field(description="Current round (0 before the first).")
    phase: str
    rounds: int = Field(description="Feedback rounds at most.")
    budget: int = Field(description="Answers (grades + comparisons) asked for at most.")
    answers: int = Field(description="Answers received so far.")
    grades_wanted: int = Field(description="Items of the current round still unanswered.")
    grades_received: int = Field(description="Items of the current round answered.")
    wanted_on_grade_page: int = Field(0, description="Of those wanted: grades.")
    wanted_on_compare_page: int = Field(0, description="Of those wanted: comparisons.")
    stop_reason: str | None
    controller_set_id: int | None
    regions: list[CampaignRegion]
    history: list[CampaignRound]


class RefinementIn(_Body):
    """A refinement session to open on a test bench (``params`` per docs/bench-protocol.md:
    controller_set_id, regions, runs_per_region, bench, trust_factor, ...)."""

    params: dict[str, Any] = Field(
        description="At least ``controller_set_id``; see docs/bench-protocol.md."
    )
    client_key: ClientKey | None = Field(
        default=None, description="Idempotency key: a retry returns the same session."
    )


class RefinementRegion(BaseModel):
    """One region of a refinement session: its runs, incumbent and status."""

    region: int
    runs: int = Field(description="Runs requested so far (the incumbent's own included).")
    budget: int = Field(description="Runs at most.")
    incumbent_run: int | None = Field(description="The run whose controller leads.")
    incumbent_bench_grade: float | None = Field(description="Its mean bench grade (0–10).")
    offline_bench_grade: float | None = Field(
        description="Mean bench grade of the offline controller's run."
    )
    status: str = Field(description="open or closed.")
    reason: str | None = Field(description="Why it closed (run budget, no improvement, ...).")


class Refinement(BaseModel):
    """A refinement session: its job, phase, runs by status and per-region incumbents."""

    job: Job
    phase: str
    iteration: int = Field(description="Current iteration (0 before the first proposals).")
    bench: str
    controller_set_id: int = Field(description="The offline set being refined.")
    knob_names: list[str] = Field(
        description="Names of a run's ``knobs`` entries (log factors on the offline weights)."
    )
    runs_by_status: dict[str, int] = Field(
        description="Runs requested, uploaded, answered and withdrawn."
    )
    bench_grades: int = Field(description="Calibrators' grades of bench runs so far.")
    bench_comparisons: int = Field(
        description="Calibrators' comparisons of a candidate's bench run with the incumbent's."
    )
    regions: list[RefinementRegion]
    result_controller_set_id: int | None = Field(description="The refined set, once finished.")
    stop_reason: str | None


class RunRequest(BaseModel):
    """A run the bench should do (docs/bench-protocol.md), with its status."""

    model_config = ConfigDict(extra="allow")

    id: int
    session_id: int
    region: int
    attempt: int
    status: Literal["requested", "uploaded", "answered", "withdrawn"] = Field(
        description="requested (for the bench), uploaded (waiting for the calibrators), "
        "answered, or withdrawn (its time ran out before an upload)."
    )
    operating_point: dict[str, float]
    controller: dict[str, Any] = Field(description="Everything the bench needs to run the MPC.")
    scenario: dict[str, Any] = Field(description="The step to run and log.")
    trajectory_id: int | None = Field(description="The stored bench response, once uploaded.")


class BenchResult(BaseModel):
    """A stored bench result of one run."""

    run_id: int
    session_id: int
    trajectory_id: int
    bench: str | None
    created: bool = Field(description="False when this upload repeated a stored one.")
    features: dict[str, float] = Field(description="Features of the resampled response.")
