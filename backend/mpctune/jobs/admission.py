"""Admission of a job at submit time: its references exist, its preconditions hold, and it
fits the quotas — so a job that cannot run is refused with a 4xx naming the problem instead
of being queued to fail in a worker (or to occupy the workers for hours).

Quotas (defaults below, overridable through the environment for a deployment):

- ``MPCTUNE_QUOTA_OPEN_PER_USER``: queued + running jobs one user may have;
- ``MPCTUNE_QUOTA_OPEN_TOTAL``: queued + running jobs of everyone together;
- ``MPCTUNE_QUOTA_TUNE_EVALUATIONS``: closed-loop evaluations one tune job may ask for
  (regions × per-region budget × plants; the paper's full procedure is about 24 000).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

from mpctune.errors import ConflictError, InvalidInputError, MpctuneError, NotFoundError
from mpctune.jobs.params import JobKind, JobParams, TrainParams, TuneParams, ValidateParams
from mpctune.store import Store

DEFAULT_OPEN_PER_USER = 4
DEFAULT_OPEN_TOTAL = 16
DEFAULT_TUNE_EVALUATIONS = 120_000


class QuotaExceededError(MpctuneError):
    """A submission would exceed a quota on queued work (the message names the limit)."""


def _env_int(name: str, default: int) -> int:
    value = os.environ.get(name, "").strip()
    if not value:
        return default
    try:
        parsed = int(value)
    except ValueError:
        raise InvalidInputError(f"{name}: must be an integer, got {value!r}") from None
    if parsed < 1:
        raise InvalidInputError(f"{name}: must be >= 1, got {parsed}")
    return parsed


@dataclass(frozen=True)
class Quotas:
    """Limits on queued work and on one job's size.

    Attributes
    ----------
    open_per_user, open_total : int
        Queued + running jobs per submitter, and of everyone.
    tune_evaluations : int
        Closed-loop evaluations one tune job may ask for.
    """

    open_per_user: int = DEFAULT_OPEN_PER_USER
    open_total: int = DEFAULT_OPEN_TOTAL
    tune_evaluations: int = DEFAULT_TUNE_EVALUATIONS

    @classmethod
    def from_environment(cls) -> Quotas:
        """The quotas of this deployment (module docstring), defaults where unset."""
        return cls(
            open_per_user=_env_int("MPCTUNE_QUOTA_OPEN_PER_USER", DEFAULT_OPEN_PER_USER),
            open_total=_env_int("MPCTUNE_QUOTA_OPEN_TOTAL", DEFAULT_OPEN_TOTAL),
            tune_evaluations=_env_int("MPCTUNE_QUOTA_TUNE_EVALUATIONS", DEFAULT_TUNE_EVALUATIONS),
        )


def tune_evaluations(params: TuneParams) -> int:
    """Closed-loop evaluations a tune job asks for (all regions, restarts and plants)."""
    from mpctune.jobs.tune import preset_of

    plants = params.resolved_plant_set()
    per_plant = len(params.region_indices()) * preset_of(params).evaluations
    return per_plant * (1 if plants is None else len(plants.plants))


def check_references(store: Store, kind: JobKind, params: JobParams) -> None:
    """Refuse a job whose referenced objects are missing or whose preconditions fail.

    Raises
    ------
    InvalidInputError
        A referenced id names nothing (``params.<field>: ... not found``).
    ConflictError
        A precondition of the kind fails (no cost model to tune against, too few labels
        to train on).
    """
    if kind is JobKind.TUNE:
        assert isinstance(params, TuneParams)
        if params.cost_model_id is None:
            if store.cost_models.latest_id() is None:
                raise ConflictError("tune needs a cost model: train one first (kind train)")
        else:
            _exists(lambda: store.cost_models.get(params.cost_model_id or 0), "cost_model_id")
    elif kind is JobKind.VALIDATE:
        assert isinstance(params, ValidateParams)
        _exists(lambda: store.controller_sets.get(params.controller_set_id), "controller_set_id")
    elif kind is JobKind.TRAIN:
        assert isinstance(params, TrainParams)
        from mpctune.labelling import MIN_LABELS

        n = store.labels.count(human_only=not params.use_synthetic)
        if n < MIN_LABELS:
            raise ConflictError(
                f"train needs at least {MIN_LABELS} labels to train on, there are {n}: "
                "grade more responses first"
            )


def _exists(get: Callable[[], object], field: str) -> None:
    try:
        get()
    except NotFoundError as exc:
        raise InvalidInputError(f"params.{field}: {exc}") from None


def check_quotas(
    store: Store, kind: JobKind, params: JobParams, submitted_by: int | None, quotas: Quotas
) -> None:
    """Refuse a job that would exceed a quota.

    Raises
    ------
    InvalidInputError
        The job alone is larger than ``quotas.tune_evaluations``.
    QuotaExceededError
        The submitter (or everyone) has as many open jobs as allowed.
    """
    if kind is JobKind.TUNE:
        assert isinstance(params, TuneParams)
        n = tune_evaluations(params)
        if n > quotas.tune_evaluations:
            raise InvalidInputError(
                f"params: this tune asks for {n} closed-loop evaluations, over the limit of "
                f"{quotas.tune_evaluations} per job (fewer regions, restarts, initial points "
                "or iterations)"
            )
    check_open_jobs(store, submitted_by, quotas)


def check_open_jobs(store: Store, submitted_by: int | None, quotas: Quotas) -> None:
    """Refuse one more open job past the per-user or global quota (QuotaExceededError)."""
    if submitted_by is not None:
        mine = store.jobs.count_open(submitted_by=submitted_by)
        if mine >= quotas.open_per_user:
            raise QuotaExceededError(
                f"quota: you have {mine} queued or running jobs, the limit per user is "
                f"{quotas.open_per_user}; wait for one to finish or cancel one"
            )
    total = store.jobs.count_open()
    if total >= quotas.open_total:
        raise QuotaExceededError(
            f"quota: {total} jobs are queued or running, the limit for everyone is "
            f"{quotas.open_total}; try again when one has finished"
        )
