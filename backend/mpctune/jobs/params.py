"""Job kinds and their parameters, validated with pydantic (the contract is docs/api.md).

Every job kind has one parameter model; :func:`validate_params` turns a raw ``params``
mapping from a REST request into that model or raises
:class:`mpctune.errors.InvalidInputError` naming each offending field and why.
:func:`params_schemas` gives each model's JSON schema (``GET /api/v1/job-kinds``), from
which the browser builds its job form: a field's ``title`` is its label, ``x-widget`` names
a control that lists stored objects or plants.

The tuning budget has the library's names (:class:`mpctune.tuning.Preset`): ``n_initial``,
``iterations``, ``n_restarts``.  The former REST names ``initial_points`` and ``restarts``
are still accepted (deprecated, :data:`DEPRECATED_NAMES`).
"""

from __future__ import annotations

import enum
import warnings
from collections.abc import Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any, Literal, TypeVar

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    ValidationError,
    field_validator,
    model_validator,
)

from mpctune.conventions import N_REGIONS as N_REGIONS  # re-exported (was defined here)
from mpctune.errors import InvalidInputError

# mpctune.plant.plantset is imported inside the functions that resolve plants: importing it
# imports the plant package and numba (seconds), which the API process never needs.
if TYPE_CHECKING:
    from mpctune.plant.plantset import PlantSet

#: Largest stored id (the databases' 32-bit INTEGER): a larger one is refused at submit.
MAX_ID = 2_147_483_647
#: Deprecated tune parameter names → their current names (still accepted as input).
DEPRECATED_NAMES = {"initial_points": "n_initial", "restarts": "n_restarts"}
_DEPRECATED_JSON: dict[str, Any] = dict(DEPRECATED_NAMES)

_REGIONS_TITLE = f"regions (e.g. 0,3,7; empty = all {N_REGIONS})"


def _widget(name: str, **extra: Any) -> dict[str, Any]:
    """JSON-schema extension naming the browser control of a field (see module doc)."""
    return {"x-widget": name, **extra}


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

    n_closed_loop: int = Field(40, ge=0, le=2000, title="closed-loop responses")
    n_synthetic: int = Field(20, ge=0, le=2000, title="synthetic responses")
    regions: list[int] | None = Field(None, title=_REGIONS_TITLE)
    seed: int = Field(0, ge=0, title="seed")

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
    rater_effects : bool
        Fit each calibrator's bias, scale and noise jointly with the network
        (:func:`mpctune.costmodel.raters.train_with_rater_effects`; three trainings).
    test_fraction : float
        Share of the graded responses held out for the model's test metrics (never trained
        on).  A campaign sets 0: every answer trains, and its check is the previous round's
        model on the new answers (``pair_accuracy``).
    """

    cost_model_name: str = Field("default", min_length=1, max_length=64, title="model name")
    ensemble: int = Field(5, ge=1, le=20, title="ensemble members")
    seed: int = Field(0, ge=0, title="seed")
    use_synthetic: bool = Field(True, title="use synthetic labels")
    rater_effects: StrictBool = Field(False, title="fit rater effects")
    test_fraction: float = Field(0.15, ge=0.0, le=0.5, title="test share")


def check_plant_set(value: str | dict[str, Any] | None) -> str | dict[str, Any] | None:
    """``value`` as given if it is None, a named plant set or a set's JSON form (a
    ValueError naming the problem otherwise: the params validators' contract)."""
    if value is not None:
        from mpctune.plant.plantset import plant_set  # lazy: see the module's imports

        try:
            plant_set(value)
        except InvalidInputError as exc:
            raise ValueError(str(exc)) from None
    return value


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
    n_initial : int
        Random initial weight sets scored per region; the ``n_restarts`` best are optimised
        (formerly ``initial_points``, still accepted).
    iterations : int
        Gradient-free iterations per restart.
    n_restarts : int
        Independent optimisations per region (each a durable child), from the best initial
        points; the best result is kept (formerly ``restarts``, still accepted).
    seed : int
        Root seed; each (region, restart) child derives its own stream from it.
    plant_set : str or dict or None
        Plants a candidate is scored on: a name of
        :data:`mpctune.plant.plantset.NAMED_PLANT_SETS` or the JSON form of a
        :class:`~mpctune.plant.plantset.PlantSet` (``{"plants": [...], "aggregate",
        "quantile", "guard"}``); None for the design model alone.  Checked at submit; kept as given
        (JSON), resolved by :meth:`resolved_plant_set`.
    aggregate : {"mean", "worst", "quantile"} or None
        Overrides the plant set's rule of combining costs over its plants.
    offset_free : bool
        Tune the offset-free MPC (disturbance model + Kalman filter,
        :mod:`mpctune.mpc.offsetfree`) instead of the paper's controller.  Off by default:
        it removes the steady offsets of plants whose equilibria differ from the design
        model's, but with the quick demo's small cost model its tuned set lost to the
        default weights in 2 of 12 regions on the design model (README, "What to expect").
    polish_candidates : int
        When the plant set has a higher-fidelity plant (the engine stand-in), each region's
        result is then polished on it (:mod:`mpctune.tuning.polish`): this many knob
        settings within a factor 3 of the result, then half as many about the best, each
        scored on every plant of the set; a polish is kept only if the EUDC on that plant
        tracks within 5 % of the unpolished set and no worse than the default weights' EGR
        rate.  0: no polish.
    polish_rounds : int
        Rounds of the polish, each about the last one's result.
    cycle_fallback : bool
        After the polish, if the EUDC on the engine stand-in still tracks the EGR rate worse
        than the default weights there, move the regions that cost it most to calmer
        actuators or back toward the default weights until it does not
        (:func:`mpctune.tuning.cycle_fallback`): a set fit to deploy, at the price of
        step-response gains in those regions.  On by default.
    """

    model_config = ConfigDict(json_schema_extra={"x-deprecated-names": _DEPRECATED_JSON})

    cost_model_id: int | None = Field(
        None, ge=1, le=MAX_ID, title="cost model", json_schema_extra=_widget("cost_model")
    )
    regions: list[int] | None = Field(None, title=_REGIONS_TITLE)
    preset: Literal["default", "paper"] = Field("default", title="preset")
    n_initial: int = Field(20, ge=1, le=500, title="initial points")
    iterations: int = Field(50, ge=0, le=2000, title="iterations")
    n_restarts: int = Field(1, ge=1, le=16, title="restarts per region")
    seed: int = Field(0, ge=0, title="seed")
    plant_set: str | dict[str, Any] | None = Field(
        None, title="plant set", json_schema_extra=_widget("plant_set")
    )
    aggregate: Literal["mean", "worst", "quantile"] | None = Field(
        None, title="aggregate over plants", json_schema_extra={"x-placeholder": "the set's own"}
    )
    offset_free: StrictBool = Field(False, title="offset-free MPC")
    polish_candidates: int = Field(
        128, ge=0, le=2000, title="polish on the engine stand-in (candidates; 0: off)"
    )
    polish_rounds: int = Field(2, ge=1, le=5, title="polish rounds")
    cycle_fallback: StrictBool = Field(
        True, title="fall back toward the default weights where the engine's EUDC needs it"
    )

    _regions = field_validator("regions")(_check_regions)

    @field_validator("polish_candidates")
    @classmethod
    def _polish_candidates(cls, value: int) -> int:
        if value == 1:
            raise ValueError("a polish needs at least 2 candidates (0 turns it off)")
        return value

    @model_validator(mode="before")
    @classmethod
    def _current_names(cls, data: Any) -> Any:
        """Map the deprecated names (:data:`DEPRECATED_NAMES`) to the current ones."""
        if not isinstance(data, Mapping) or not any(old in data for old in DEPRECATED_NAMES):
            return data
        data = dict(data)
        for old, new in DEPRECATED_NAMES.items():
            if old not in data:
                continue
            value = data.pop(old)
            if new in data and data[new] != value:
                raise ValueError(f"{old}: deprecated name of {new}; give {new} only")
            data[new] = value
            warnings.warn(
                f"tune params: {old!r} is deprecated, use {new!r}", DeprecationWarning, stacklevel=2
            )
        return data

    @property
    def initial_points(self) -> int:
        """Deprecated name of :attr:`n_initial`."""
        return self.n_initial

    @property
    def restarts(self) -> int:
        """Deprecated name of :attr:`n_restarts`."""
        return self.n_restarts

    @field_validator("plant_set")
    @classmethod
    def _known_plant_set(cls, value: str | dict[str, Any] | None) -> str | dict[str, Any] | None:
        return check_plant_set(value)

    @model_validator(mode="after")
    def _aggregate_needs_a_set(self) -> TuneParams:
        if self.aggregate is not None and self.plant_set is None:
            raise ValueError("aggregate: overrides a plant_set's rule; give plant_set too")
        return self

    def uses_offset_free(self) -> bool:
        """Whether the job tunes the offset-free controller (``offset_free`` resolved)."""
        return bool(self.offset_free)

    def region_indices(self) -> list[int]:
        """The regions to tune, sorted."""
        return list(range(N_REGIONS)) if self.regions is None else list(self.regions)

    def resolved_plant_set(self) -> PlantSet | None:
        """The :class:`~mpctune.plant.plantset.PlantSet` to tune on (aggregate applied), or
        None when no ``plant_set`` was given."""
        if self.plant_set is None:
            return None
        from mpctune.plant.plantset import plant_set  # lazy: see the module's imports

        resolved = plant_set(self.plant_set)
        return resolved if self.aggregate is None else replace(resolved, aggregate=self.aggregate)


DEFAULT_VALIDATION_PLANTS = ("airpath4", "wahlstrom")


def _check_plant_names(names: list[str]) -> list[str]:
    from mpctune.plant.plantset import NAMED_PLANTS  # lazy: see the module's imports

    if not names:
        raise ValueError("must list at least one plant")
    unknown = [n for n in names if n not in NAMED_PLANTS]
    if unknown:
        raise ValueError(f"unknown plant(s) {unknown}; named plants are {list(NAMED_PLANTS)}")
    if len(set(names)) != len(names):
        raise ValueError("plants must not repeat")
    return names


class ValidateParams(_Params):
    """Validate a stored controller set against the default weights on one or more plants.

    Attributes
    ----------
    controller_set_id : int
        The controller set to validate.
    plants : list of str or None
        Names of :data:`mpctune.plant.plantset.NAMED_PLANTS`, in order; None for
        :data:`DEFAULT_VALIDATION_PLANTS` (the design model and the higher-fidelity plant).
    plant : str or None
        The former single-plant form (``{"plant": "wahlstrom"}`` = ``plants: ["wahlstrom"]``);
        give ``plant`` or ``plants``, not both.
    regions : list of int or None
        Regions whose step responses are compared; None for all twelve.
    eudc : bool
        Also run the EUDC drive cycle (tuned and default) on every plant.
    """

    controller_set_id: int = Field(
        ..., ge=1, le=MAX_ID, title="controller set", json_schema_extra=_widget("controller")
    )
    plants: list[str] | None = Field(
        None,
        title="plants",
        json_schema_extra=_widget("plants", **{"x-default": list(DEFAULT_VALIDATION_PLANTS)}),
    )
    plant: str | None = Field(
        None, title="plant (former single-plant form)", json_schema_extra=_widget("none")
    )
    regions: list[int] | None = Field(None, title=_REGIONS_TITLE)
    eudc: StrictBool = Field(True, title="run the EUDC drive cycle")

    _regions = field_validator("regions")(_check_regions)

    @field_validator("plants")
    @classmethod
    def _known_plants(cls, names: list[str] | None) -> list[str] | None:
        return None if names is None else _check_plant_names(names)

    @field_validator("plant")
    @classmethod
    def _known_plant(cls, name: str | None) -> str | None:
        return None if name is None else _check_plant_names([name])[0]

    @model_validator(mode="after")
    def _plant_or_plants(self) -> ValidateParams:
        if self.plant is not None and self.plants is not None:
            raise ValueError("plant: give plant or plants, not both")
        return self

    def plant_names(self) -> list[str]:
        """The plants to validate on, in order."""
        if self.plants is not None:
            return list(self.plants)
        return [self.plant] if self.plant is not None else list(DEFAULT_VALIDATION_PLANTS)

    def region_indices(self) -> list[int]:
        """The regions whose step responses are compared, sorted."""
        return list(range(N_REGIONS)) if self.regions is None else list(self.regions)


JobParams = GenerateParams | TrainParams | TuneParams | ValidateParams

PARAM_MODELS: dict[JobKind, type[_Params]] = {
    JobKind.GENERATE: GenerateParams,
    JobKind.TRAIN: TrainParams,
    JobKind.TUNE: TuneParams,
    JobKind.VALIDATE: ValidateParams,
}


def params_schemas() -> dict[str, dict[str, Any]]:
    """The JSON schema of each job kind's parameters, by kind name (what the browser's job
    form is built from)."""
    return {kind.value: model.model_json_schema() for kind, model in PARAM_MODELS.items()}


def parse_kind(kind: str | JobKind) -> JobKind:
    """The :class:`JobKind` named ``kind``; InvalidInputError for an unknown one."""
    try:
        return JobKind(kind)
    except ValueError:
        names = ", ".join(k.value for k in JobKind)
        message = f"kind: unknown job kind {kind!r}; expected one of {names}"
        raise InvalidInputError(message) from None


M = TypeVar("M", bound=BaseModel)


def _describe(error: ValidationError) -> str:
    parts = []
    for item in error.errors():
        where = ".".join(["params", *(str(p) for p in item["loc"])])
        message = str(item["msg"]).removeprefix("Value error, ")
        parts.append(f"{where}: {message}")
    return "; ".join(parts)


def parse_model(model: type[M], params: Mapping[str, Any] | None) -> M:
    """``params`` validated as ``model`` (omitted: its defaults); InvalidInputError naming
    each bad field (``params.<field>: <why>``)."""
    if params is not None and not isinstance(params, Mapping):
        raise InvalidInputError("params: must be a JSON object")
    try:
        return model.model_validate(dict(params or {}))
    except ValidationError as exc:
        raise InvalidInputError(_describe(exc)) from None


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
    parsed = parse_model(PARAM_MODELS[parse_kind(kind)], params)
    assert isinstance(parsed, GenerateParams | TrainParams | TuneParams | ValidateParams)
    return parsed
