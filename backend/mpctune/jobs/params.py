"""Job kinds and their parameters, validated with pydantic (the contract is docs/api.md).

Every job kind has one parameter model; :func:`validate_params` turns a raw ``params``
mapping from a REST request into that model or raises
:class:`mpctune.errors.InvalidInputError` naming each offending field and why.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from mpctune.errors import InvalidInputError

N_REGIONS = 12


class JobKind(enum.StrEnum):
    """The four kinds of durable job."""

    GENERATE = "generate"
    TRAIN = "train"
    TUNE = "tune"
    VALIDATE = "validate"


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _check_regions(regions: list[int] | None) -> list[int] | None:
    if regions is None:
        return None
    if not regions:
        raise ValueError("must list at least one region, or be omitted for all")
    bad = [r for r in regions if not 0 <= r < N_REGIONS]
    if bad:
        raise ValueError(f"region indices must lie in 0..{N_REGIONS - 1}, got {bad}")
    if len(set(regions)) != len(regions):
        raise ValueError("regions must not repeat")
    return sorted(regions)


class GenerateParams(_Params):
    """Trajectories to grade: closed-loop runs with random tunings plus synthesised ones.

    Attributes
    ----------
    n_closed_loop : int
        Closed-loop step responses with random weights, spread over the regions.
    n_synthetic : int
        Responses synthesised directly with chosen features.
    regions : list of int or None
        Region indices 0..11; None for all twelve.
    seed : int
        Seed of the job's random generator.
    """

    n_closed_loop: int = Field(40, ge=0, le=2000)
    n_synthetic: int = Field(20, ge=0, le=2000)
    regions: list[int] | None = None
    seed: int = Field(0, ge=0)

    _regions = field_validator("regions")(_check_regions)

    @model_validator(mode="after")
    def _something_to_generate(self) -> GenerateParams:
        if self.n_closed_loop + self.n_synthetic == 0:
            raise ValueError("n_closed_loop + n_synthetic must be at least 1")
        return self


class TrainParams(_Params):
    """Train a cost model on the stored labels.

    Attributes
    ----------
    cost_model_name : str
        Name under which the model is registered (versions count up per name).
    ensemble : int
        Ensemble members (for uncertainty in active learning).
    seed : int
        Training seed.
    use_synthetic : bool
        Whether the modelled expert's synthetic labels join the human ones.
    """

    cost_model_name: str = Field("default", min_length=1, max_length=64)
    ensemble: int = Field(5, ge=1, le=20)
    seed: int = Field(0, ge=0)
    use_synthetic: bool = True


class TuneParams(_Params):
    """Tune the MPC weights of all or chosen regions against a cost model.

    Attributes
    ----------
    cost_model_id : int or None
        Stored cost model to minimise; None for the latest one.
    regions : list of int or None
        Region indices 0..11; None for all twelve.
    preset : {"default", "paper"}
        Tuner constants (``"paper"``: the paper's μ, h_j and 50 iterations).
    initial_points : int
        Random initial weight sets evaluated per restart; the best one is optimised.
    iterations : int
        Gradient-free iterations per restart.
    restarts : int
        Independent optimisations per region (each a durable child); the best is kept.
    seed : int
        Root seed; each (region, restart) child derives its own stream from it.
    """

    cost_model_id: int | None = Field(None, ge=1)
    regions: list[int] | None = None
    preset: Literal["default", "paper"] = "default"
    initial_points: int = Field(20, ge=1, le=500)
    iterations: int = Field(50, ge=0, le=2000)
    restarts: int = Field(1, ge=1, le=16)
    seed: int = Field(0, ge=0)

    _regions = field_validator("regions")(_check_regions)

    def region_indices(self) -> list[int]:
        """The regions to tune, sorted."""
        return list(range(N_REGIONS)) if self.regions is None else list(self.regions)


class ValidateParams(_Params):
    """Run a stored controller set over the EUDC on one of the two plants.

    Attributes
    ----------
    controller_set_id : int
        The controller set to validate.
    plant : {"airpath4", "wahlstrom"}
        The design model or the higher-fidelity Wahlström–Eriksson plant.
    """

    controller_set_id: int = Field(..., ge=1)
    plant: Literal["airpath4", "wahlstrom"] = "airpath4"


JobParams = GenerateParams | TrainParams | TuneParams | ValidateParams

PARAM_MODELS: dict[JobKind, type[_Params]] = {
    JobKind.GENERATE: GenerateParams,
    JobKind.TRAIN: TrainParams,
    JobKind.TUNE: TuneParams,
    JobKind.VALIDATE: ValidateParams,
}


def parse_kind(kind: str | JobKind) -> JobKind:
    """The :class:`JobKind` named ``kind``; InvalidInputError for an unknown one."""
    try:
        return JobKind(kind)
    except ValueError:
        names = ", ".join(k.value for k in JobKind)
        message = f"kind: unknown job kind {kind!r}; expected one of {names}"
        raise InvalidInputError(message) from None


def _describe(error: ValidationError) -> str:
    parts = []
    for item in error.errors():
        where = ".".join(["params", *(str(p) for p in item["loc"])])
        message = str(item["msg"]).removeprefix("Value error, ")
        parts.append(f"{where}: {message}")
    return "; ".join(parts)


def validate_params(kind: str | JobKind, params: Mapping[str, Any] | None) -> JobParams:
    """Validate the parameters of a job of ``kind``.

    Parameters
    ----------
    kind : str or JobKind
        ``generate``, ``train``, ``tune`` or ``validate``.
    params : mapping or None
        Raw parameters; omitted fields take their defaults; unknown fields are rejected.

    Returns
    -------
    GenerateParams | TrainParams | TuneParams | ValidateParams

    Raises
    ------
    InvalidInputError
        Unknown kind, or a field that is missing, unknown or out of range; the message names
        each field (``params.<field>: <why>``).

    Examples
    --------
    >>> validate_params("tune", {"regions": [3, 1], "iterations": 5}).region_indices()
    [1, 3]
    """
    model = PARAM_MODELS[parse_kind(kind)]
    if params is not None and not isinstance(params, Mapping):
        raise InvalidInputError("params: must be a JSON object")
    try:
        parsed = model.model_validate(dict(params or {}))
    except ValidationError as exc:
        raise InvalidInputError(_describe(exc)) from None
    assert isinstance(parsed, GenerateParams | TrainParams | TuneParams | ValidateParams)
    return parsed
