"""Frozen value objects that leave the store (ORM objects never do).

Arrays are float64 numpy arrays, marked read-only; JSON payloads are plain ``dict``/``list``
values as decoded from the database.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
JSONDict = dict[str, Any]


class Role(enum.StrEnum):
    """User roles, ordered: each can do everything the roles before it can."""

    CALIBRATOR = "calibrator"
    ENGINEER = "engineer"
    ADMIN = "admin"

    @property
    def rank(self) -> int:
        """0 for calibrator, 1 for engineer, 2 for admin."""
        return _ROLE_RANK[self]

    def allows(self, required: Role) -> bool:
        """Whether this role may do what ``required`` may."""
        return self.rank >= required.rank


_ROLE_RANK = {Role.CALIBRATOR: 0, Role.ENGINEER: 1, Role.ADMIN: 2}


class JobStatus(enum.StrEnum):
    """Job states: queued → running → succeeded | failed | cancelled (queued → cancelled too)."""

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def is_terminal(self) -> bool:
        """Whether no further transition is allowed."""
        return self in (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)


ALLOWED_TRANSITIONS: dict[JobStatus, frozenset[JobStatus]] = {
    JobStatus.QUEUED: frozenset({JobStatus.RUNNING, JobStatus.FAILED, JobStatus.CANCELLED}),
    JobStatus.RUNNING: frozenset({JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED}),
    JobStatus.SUCCEEDED: frozenset(),
    JobStatus.FAILED: frozenset(),
    JobStatus.CANCELLED: frozenset(),
}


class TrajectorySource(enum.StrEnum):
    """Where a trajectory to grade came from."""

    CLOSED_LOOP = "closed_loop"
    SYNTHETIC = "synthetic"
    #: A measured response uploaded from a test bench (a refinement session's run).
    BENCH = "bench"


class LabelKind(enum.StrEnum):
    """Who gave a grade: a person, or the modelled expert."""

    HUMAN = "human"
    SYNTHETIC = "synthetic"


class Outcome(enum.StrEnum):
    """Result of a pairwise comparison."""

    A = "a"
    B = "b"
    TIE = "tie"


@dataclass(frozen=True)
class UserRecord:
    """A user (the token itself is never stored, only its sha256)."""

    id: int
    name: str
    role: Role
    created_at: datetime
    disabled: bool = False


@dataclass(frozen=True)
class TrajectoryIn:
    """A trajectory to store for grading.

    Attributes
    ----------
    region : int
        Operating region index, 0..11.
    source : TrajectorySource or str
        ``closed_loop`` or ``synthetic``.
    t : array, shape (n,)
        Time [s].
    y_norm : array, shape (n, 2)
        Normalised boost and EGR responses (0 = start, 1 = reference) [-].
    y_phys : array, shape (n, 2)
        Physical outputs: p_im [Pa] and F_egr [-].
    reference : array, shape (2,)
        Physical reference (p_im [Pa], F_egr [-]).
    y0 : array, shape (2,)
        Physical outputs at the start of the step.
    feature_set : str
        Name of the feature set of ``features``.
    feature_version : int
        Its version.
    features : array, shape (d,)
        Feature values in the feature set's order and units.
    u : array, shape (n, 3) or None
        Inputs (u_thr, u_egr, u_vgt) [% open]; None for synthesised responses.
    weights : dict or None
        MPC weights that produced it (``Weights.to_dict()``), None if synthesised.
    key : str or None
        Optional idempotency key (e.g. ``"job12:region3:7"``): adding a trajectory whose key
        exists returns the stored id instead of a duplicate.
    job_id : int or None
        The generate job that made it.
    """

    region: int
    source: TrajectorySource | str
    t: FloatArray
    y_norm: FloatArray
    y_phys: FloatArray
    reference: FloatArray
    y0: FloatArray
    feature_set: str
    feature_version: int
    features: FloatArray
    u: FloatArray | None = None
    weights: JSONDict | None = None
    key: str | None = None
    job_id: int | None = None


@dataclass(frozen=True)
class TrajectoryRecord:
    """A stored trajectory; arrays as in :class:`TrajectoryIn`."""

    id: int
    region: int
    source: TrajectorySource
    t: FloatArray
    y_norm: FloatArray
    y_phys: FloatArray
    reference: FloatArray
    y0: FloatArray
    feature_set: str
    feature_version: int
    features: FloatArray
    u: FloatArray | None
    weights: JSONDict | None
    key: str | None
    job_id: int | None
    n_labels: int
    created_at: datetime


@dataclass(frozen=True)
class LabelRecord:
    """A grade 0–10 (higher is better) of one trajectory."""

    id: int
    trajectory_id: int
    user_id: int | None
    grade: float
    kind: LabelKind
    client_key: str
    time_taken_ms: int | None
    created_at: datetime
    deleted_at: datetime | None = None
    deleted_by: int | None = None


@dataclass(frozen=True)
class AuditRecord:
    """One audit event: ``actor_id`` did ``action`` to ``object_kind`` ``object_id``."""

    id: int
    at: datetime
    actor_id: int | None
    action: str
    object_kind: str
    object_id: int
    detail: JSONDict


@dataclass(frozen=True)
class ComparisonRecord:
    """A pairwise preference between trajectories ``a_id`` and ``b_id``."""

    id: int
    a_id: int
    b_id: int
    user_id: int | None
    outcome: Outcome
    client_key: str
    created_at: datetime
    #: Per-output verdicts ``{"boost": Outcome value, "egr": ...}`` or ``None``.
    verdicts: JSONDict | None = None


@dataclass(frozen=True)
class TrainingSet:
    """Labels joined with their trajectories' features, ready for a cost model.

    Attributes
    ----------
    label_ids, trajectory_ids : int arrays, shape (n,)
    features : array, shape (n, d)
    grades : array, shape (n,)
        Grades 0–10.
    rater_ids : int array, shape (n,)
        User id, -1 for synthetic labels.
    kinds : tuple of str, length n
        ``"human"`` or ``"synthetic"``.
    regions : int array, shape (n,)
    feature_set : str
    feature_version : int
    """

    label_ids: npt.NDArray[np.int64]
    trajectory_ids: npt.NDArray[np.int64]
    features: FloatArray
    grades: FloatArray
    rater_ids: npt.NDArray[np.int64]
    kinds: tuple[str, ...]
    regions: npt.NDArray[np.int64]
    feature_set: str
    feature_version: int


@dataclass(frozen=True)
class CostModelRecord:
    """A trained cost model: the serialised artefact (``CostModel.to_bytes()``) and metadata."""

    id: int
    name: str
    version: int
    feature_set: str
    metrics: JSONDict
    provenance: JSONDict
    n_labels: int
    created_at: datetime
    artifact: bytes = field(repr=False)


@dataclass(frozen=True)
class JobRecord:
    """A durable job's row; ``progress`` is a fraction in [0, 1]."""

    id: int
    kind: str
    params: JSONDict
    status: JobStatus
    progress: float
    message: str
    error: str | None
    result: JSONDict | None
    workflow_id: str | None
    cancel_requested: bool
    submitted_by: int | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    client_key: str | None = None
    cancelled_by: int | None = None


@dataclass(frozen=True)
class RegionResultRecord:
    """One (region, restart) tuning result of a job; unique on (job_id, region, restart)."""

    id: int
    job_id: int
    region: int
    restart: int
    payload: JSONDict
    created_at: datetime


@dataclass(frozen=True)
class ControllerSetRecord:
    """A tuned switched-MPC controller set.

    Attributes
    ----------
    regions : list of dict
        One entry per region: ``{"region": int, "theta": [n_e rpm, u_delta mg],
        "P": 4×4, "Q": 4×4, "R": 3×3 nested lists, "score_default": float | None,
        "score_tuned": float | None}``.
    provenance : dict
        At least ``cost_model_id``, ``plant``, ``seed``, ``preset`` when known.
    responses : dict or None
        Step responses keyed by region index as a string: ``{"3": {"t": [...],
        "default": {"y1": [...], "y2": [...]}, "tuned": {"y1": [...], "y2": [...]}}}``.
    validation : dict or None
        Drive-cycle validation: ``{"plant": str, "t": [...], "boost": [...],
        "boost_ref": [...], "egr": [...], "egr_ref": [...], "tracking": {...}}``.
    """

    id: int
    job_id: int | None
    cost_model_id: int | None
    regions: list[JSONDict]
    provenance: JSONDict
    responses: JSONDict | None
    validation: JSONDict | None
    created_at: datetime


@dataclass(frozen=True)
class ValidationRecord:
    """One stored validation of a controller set (all are kept, newest has the highest id).

    Attributes
    ----------
    controller_set_id : int
    job_id : int or None
        The ``validate`` job that made it (None for a migrated legacy slot or a gone job).
    plants : list of str
        Plant names validated on, in order.
    summary : dict
        Small figures: ``verdict`` (``{"fit_to_deploy": bool, "reasons": [str], ...}`` or
        None for a legacy row), ``per_plant`` (per region: features, failure flags and
        predicted grades of tuned / default / previous; EUDC tracking), ``legacy``.
        Format in :mod:`mpctune.jobs.validate`.
    series : dict or None
        Large arrays for plots: ``{"responses": {plant: {region: {...}}}, "cycles":
        {plant: {...}}}``; a legacy row holds ``{"legacy_cycle": <old slot>}``.
    """

    id: int
    controller_set_id: int
    job_id: int | None
    created_at: datetime
    plants: list[str]
    summary: JSONDict
    series: JSONDict | None


@dataclass(frozen=True)
class WorkerRecord:
    """A job worker as last heard of: its identity and heartbeat times.

    ``claimed_by`` is set while another worker takes over the pending jobs of this one,
    found dead (no heartbeat for the stale time).
    """

    executor_id: str
    hostname: str
    pid: int
    started_at: datetime
    last_seen: datetime
    claimed_by: str | None
    #: When the worker finished warming up (compiling kernels); ``None`` while it still is.
    ready_at: datetime | None = None
