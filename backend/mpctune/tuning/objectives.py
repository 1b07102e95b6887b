"""What the tuner minimises: a cost of the closed-loop step response of candidate weights.

An objective is a picklable callable ``objective(region, weights) -> costs`` taking a batch of
candidate :class:`~mpctune.mpc.Weights` for one region and returning one cost per candidate
(lower is better), with a :class:`ObjectiveProvenance` saying what it is.  The two provided
simulate the batch (:func:`mpctune.sim.step_responses`), extract the response features and
score them:

- :class:`LearnedCost` — the learned cost Ĉ_h = ``CostModel.badness`` (optionally plus
  κ × ensemble spread, so the tuner stays where the model has evidence);
- :class:`FeatureCost` — a given function of the features, e.g. a simulated calibrator's
  ``true_badness`` (benchmarks; "best achievable" references).

Both may score a candidate on a *plant set* (:class:`mpctune.plant.plantset.PlantSet`)
instead of one plant: the candidate's response on every plant of the set is scored with the
same cost (the learned cost is a function of the response, so one model serves every plant)
and the costs are combined by the set's rule (mean, worst case or a quantile).  Either may
run the offset-free controller (:class:`mpctune.mpc.OffsetFree`).

Failed responses score badly: the features already penalise unsettled outputs continuously
(``mpctune.features``); oscillating, stalled or chattering responses, and simulations that
raise, score at least ``failure_cost`` (10 = the worst grade's badness) on that plant, and a
candidate that fails so on *any* plant of the set scores at least ``failure_cost`` combined,
whatever the rule: under the mean a chattering response on one plant of five would otherwise
cost only ``failure_cost / 5`` and win whenever nearly every candidate chatters there (seen
on the higher-fidelity plant: the robust set's winners chattered there in 8 of 12 regions).

The configuration is checked when an objective is built (a misspelt plant, a cost that is not
callable, a model of another feature set raise at once); afterwards only a failed simulation
counts as a failed response.
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError, MpctuneError
from mpctune.features import EXTENDED, Features, FeatureSet, response_features
from mpctune.mpc import OffsetFree, Weights
from mpctune.plant.plantset import PlantSet, PlantSpec, plant_spec

if TYPE_CHECKING:
    from mpctune.costmodel import CostModel

FloatArray = NDArray[np.float64]
FeatureScore = Callable[[FloatArray], FloatArray]
"""A cost of feature vectors: ``(n, l) -> (n,)``, lower is better."""

#: Badness of the worst grade; failed responses score at least this by default.
WORST_BADNESS = 10.0


@dataclass(frozen=True)
class ObjectiveProvenance:
    """What an objective is, recorded with every tuning result.

    Attributes
    ----------
    kind : {"learned", "given"}
        Learned cost model or a given feature cost.
    name : str
        Human-readable name (cost model name, calibrator preset ...).
    plant : str
        Name of the plant simulated, or of the plant set.
    feature_set : str
        ``"<name> v<version>"`` of the features scored.
    cost_model_id : str or None
        Identifier of the cost model (store id, or a content digest).
    cost_model_version : str or None
        Its version.
    uncertainty_penalty : float
        κ of the ensemble-disagreement penalty (0: none).
    failure_cost : float
        Floor of the cost of a failed response.
    plant_set : dict or None
        JSON form of the plant set scored on (None: the single ``plant``).
    offset_free : dict or None
        The offset-free option of the controller (None: the paper's controller).
    precondition_s : float
        How long the MPC held the start point before the step (0: the spec's open-loop
        start; :func:`mpctune.sim.step_response`).
    """

    kind: str
    name: str
    plant: str
    feature_set: str
    cost_model_id: str | None = None
    cost_model_version: str | None = None
    uncertainty_penalty: float = 0.0
    failure_cost: float = WORST_BADNESS
    plant_set: dict[str, Any] | None = None
    offset_free: dict[str, Any] | None = None
    precondition_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dict(self.__dict__)


@runtime_checkable
class RegionObjective(Protocol):
    """The objective protocol: costs of a batch of candidate weights for one region."""

    @property
    def provenance(self) -> ObjectiveProvenance: ...

    def __call__(self, region: Any, weights: Sequence[Weights]) -> FloatArray: ...


@dataclass(frozen=True)
class ResponseObjective(ABC):
    """Simulate, extract features, score; subclasses define :meth:`score`.

    ``plant`` is one plant (a name of :data:`mpctune.plant.plantset.NAMED_PLANTS` or a
    :class:`PlantSpec`); ``plants``, when given, is the set scored instead.
    """

    plant: str | PlantSpec = "airpath4"
    feature_set: FeatureSet = EXTENDED
    failure_cost: float = WORST_BADNESS
    horizon: int = 20
    plants: PlantSet | None = None
    offset_free: OffsetFree | None = None
    precondition_s: float = 0.0
    _baseline_cache: dict[Any, FloatArray] = field(
        init=False, repr=False, compare=False, default_factory=dict
    )

    def __post_init__(self) -> None:
        object.__setattr__(self, "plant", plant_spec(self.plant))
        if self.plants is not None and not isinstance(self.plants, PlantSet):
            raise InvalidInputError(f"plants must be a PlantSet, got {type(self.plants).__name__}")
        if not isinstance(self.feature_set, FeatureSet):
            raise InvalidInputError(
                f"feature_set must be a FeatureSet, got {type(self.feature_set).__name__}"
            )
        if not np.isfinite(self.failure_cost):
            raise InvalidInputError(f"failure_cost must be finite, got {self.failure_cost}")
        if not isinstance(self.horizon, int) or not 1 <= self.horizon <= 200:
            raise InvalidInputError(f"horizon must be an int in [1, 200], got {self.horizon!r}")
        if self.offset_free is not None and not isinstance(self.offset_free, OffsetFree):
            raise InvalidInputError("offset_free must be an OffsetFree option or None")
        from mpctune.sim.step import hold_steps

        hold_steps(self.precondition_s)  # a whole number of samples, or raise now

    @property
    def plant_set(self) -> PlantSet:
        """The plants scored on (a one-plant set when ``plants`` is not given)."""
        if self.plants is not None:
            return self.plants
        spec = plant_spec(self.plant)
        return PlantSet((spec,), aggregate="mean", name=spec.name)

    def __call__(self, region: Any, weights: Sequence[Weights]) -> FloatArray:
        """Costs of ``weights`` in ``region`` combined over the plants, shape (len(weights),)."""
        plants = self.plant_set
        scored = [self.scored_on(spec, region, weights) for spec in plants.plants]
        baseline = self.baseline_costs(region) if plants.guard else None
        combined = plants.combine(np.vstack([costs for costs, _ in scored]), baseline)
        failed = np.any(np.vstack([hard for _, hard in scored]), axis=0)
        return np.where(failed, np.maximum(combined, self.failure_cost), combined)

    def baseline_costs(self, region: Any) -> FloatArray:
        """Cost of the default weights on each plant of the set, shape (n_plants,) (the
        guard's baseline; computed once per region and process)."""
        theta = getattr(region, "theta", None)
        key = id(region) if theta is None else (getattr(region, "index", None), *map(float, theta))
        cache = self._baseline_cache
        if key not in cache:
            cache[key] = np.array(
                [self.costs_on(p, region, [Weights.default()])[0] for p in self.plant_set.plants]
            )
        return cache[key]

    def costs_on(self, plant: PlantSpec, region: Any, weights: Sequence[Weights]) -> FloatArray:
        """Costs of ``weights`` on one ``plant``, shape (len(weights),)."""
        return self.scored_on(plant, region, weights)[0]

    def scored_on(
        self, plant: PlantSpec, region: Any, weights: Sequence[Weights]
    ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Costs on ``plant`` and which candidates failed there (hard flag or no response;
        a failed candidate costs at least ``failure_cost``)."""
        features = self.features(region, weights, plant=plant)
        ok = [f is not None for f in features]
        costs = np.full(len(weights), self.failure_cost + 1.0)
        if any(ok):
            F = np.vstack([f.values for f in features if f is not None])
            costs[np.asarray(ok)] = self.score(F)
        hard = np.array([f is None or _hard_failure(f) for f in features], dtype=bool)
        return np.where(hard, np.maximum(costs, self.failure_cost), costs), hard

    def features(
        self, region: Any, weights: Sequence[Weights], *, plant: PlantSpec | None = None
    ) -> list[Features | None]:
        """Features of each candidate's step response on ``plant`` (default the first of the
        set; ``None`` where the simulation failed)."""
        spec = self.plant_set.plants[0] if plant is None else plant
        responses = self._simulate(spec, region, weights)
        return [None if r is None else response_features(r, self.feature_set) for r in responses]

    def _sim_options(self, plant: PlantSpec) -> dict[str, Any]:
        options: dict[str, Any] = {"plant": plant, "horizon": self.horizon}
        if self.offset_free is not None:
            options["offset_free"] = self.offset_free
        if self.precondition_s:
            options["precondition_s"] = self.precondition_s
        return options

    def _simulate(self, plant: PlantSpec, region: Any, weights: Sequence[Weights]) -> list[Any]:
        from mpctune.sim import step_response, step_responses

        options = self._sim_options(plant)
        try:
            return list(step_responses([region] * len(weights), list(weights), **options))
        except MpctuneError:
            # One bad candidate must not sink the batch: retry one by one, mark failures.
            out: list[Any] = []
            for w in weights:
                try:
                    out.append(step_response(region, w, **options))
                except MpctuneError:
                    out.append(None)
            return out

    @abstractmethod
    def score(self, F: FloatArray) -> FloatArray:
        """Cost of feature vectors ``(n, l) -> (n,)``."""

    def _feature_set_label(self) -> str:
        return f"{self.feature_set.name} v{self.feature_set.version}"

    def _provenance_fields(self) -> dict[str, Any]:
        plants = self.plant_set
        return {
            "plant": plants.name,
            "feature_set": self._feature_set_label(),
            "failure_cost": self.failure_cost,
            "plant_set": plants.to_dict(),
            "offset_free": None if self.offset_free is None else self.offset_free.to_dict(),
            "precondition_s": float(self.precondition_s),
        }


def _hard_failure(features: Features) -> bool:
    failure = features.failure
    return failure is not None and failure.unacceptable


@dataclass(frozen=True, eq=False)
class LinearFeatureScore:
    """``F @ coefficients``: a feature cost written by feature name (picklable).

    Attributes
    ----------
    names : tuple of str
        The feature set's names, in column order.
    coefficients : ndarray, shape (l,)
        Weight of each column (0 for features not named).
    """

    names: tuple[str, ...]
    coefficients: FloatArray

    @classmethod
    def from_mapping(
        cls, weights: Mapping[str, float], feature_set: FeatureSet
    ) -> LinearFeatureScore:
        """Check the names against ``feature_set`` and build the column weights."""
        if not isinstance(weights, Mapping) or not weights:
            raise InvalidInputError(
                "feature weights must be a non-empty mapping of feature name to weight, e.g. "
                "{'y1_overshoot': 2.0}"
            )
        valid = feature_set.names
        unknown = sorted(str(k) for k in weights if k not in valid)
        if unknown:
            raise InvalidInputError(
                f"unknown feature name(s) {unknown} for feature set {feature_set.name!r} "
                f"v{feature_set.version}; valid names: {', '.join(valid)}"
            )
        coefficients = np.zeros(len(valid))
        for key, value in weights.items():
            w = float(value)
            if not np.isfinite(w):
                raise InvalidInputError(f"weight of {key!r} must be finite, got {value!r}")
            coefficients[valid.index(key)] = w
        if not np.any(coefficients):
            raise InvalidInputError("every feature weight is zero: the cost would be constant")
        coefficients.setflags(write=False)
        return cls(names=tuple(valid), coefficients=coefficients)

    def __call__(self, F: FloatArray) -> FloatArray:
        """Cost of feature rows ``(n, l) -> (n,)``."""
        out: FloatArray = np.asarray(F, dtype=np.float64) @ self.coefficients
        return out

    def as_dict(self) -> dict[str, float]:
        """Feature name → weight, for the features with a non-zero weight."""
        return {n: float(c) for n, c in zip(self.names, self.coefficients, strict=True) if c}

    def label(self) -> str:
        """``"name*weight + ..."``: the default provenance name."""
        return " + ".join(f"{n}*{w:g}" for n, w in self.as_dict().items())


@dataclass(frozen=True)
class FeatureCost(ResponseObjective):
    """A given cost function of the response features (e.g. a calibrator's true cost).

    Parameters
    ----------
    cost : callable
        ``(n, l) -> (n,)`` feature cost, lower is better; must be picklable to run in
        worker processes (a bound method of a frozen object is).  To write a weighted sum
        of features by name use :meth:`from_weights`.
    name : str
        Name recorded in the provenance.
    plant, feature_set, failure_cost, horizon
        As in the module docstring.
    """

    cost: FeatureScore | None = None
    name: str = "given"

    @classmethod
    def from_weights(
        cls,
        weights: Mapping[str, float],
        *,
        feature_set: FeatureSet = EXTENDED,
        name: str | None = None,
        **options: Any,
    ) -> FeatureCost:
        """A weighted sum of features written by name: ``Σ weights[name] · feature[name]``.

        Parameters
        ----------
        weights : mapping of str to float
            Feature name → weight (units: cost per unit of that feature, e.g. per % of
            overshoot or per s of settling time); features not named weigh 0.
        feature_set : FeatureSet
            Whose names are valid (default ``EXTENDED``).
        name : str, optional
            Provenance name (default: the weights written out).
        **options
            Further fields (``plant``, ``plants``, ``failure_cost``, ``horizon``,
            ``offset_free``).

        Raises
        ------
        InvalidInputError
            A name is not a feature of ``feature_set`` (the message lists the valid ones),
            a weight is not finite, or no weight is non-zero.

        Notes
        -----
        Hard failures score at least ``failure_cost`` (default 10): choose weights that put
        acceptable responses well below it.

        Examples
        --------
        >>> cost = FeatureCost.from_weights({"y1_overshoot": 2.0, "y2_settling_time": 1.0})
        >>> cost.provenance.name
        'y1_overshoot*2 + y2_settling_time*1'
        """
        score = LinearFeatureScore.from_mapping(weights, feature_set)
        label = name if name is not None else score.label()
        return cls(cost=score, name=label, feature_set=feature_set, **options)

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.cost, LinearFeatureScore) and self.cost.names != self.feature_set.names:
            raise InvalidInputError(
                "the named feature weights were written for another feature set than this "
                "objective's; build it with FeatureCost.from_weights(..., feature_set=...)"
            )
        if not callable(self.cost):
            raise InvalidInputError(
                "FeatureCost needs a callable cost of the features, e.g. "
                "FeatureCost(cost=calibrator.true_badness) (the first positional field is "
                "the plant)"
            )

    def score(self, F: FloatArray) -> FloatArray:
        """Apply the given cost."""
        assert self.cost is not None  # checked in __post_init__
        return np.asarray(self.cost(F), dtype=np.float64).reshape(len(F))

    @property
    def provenance(self) -> ObjectiveProvenance:
        """Provenance of this objective."""
        return ObjectiveProvenance(kind="given", name=self.name, **self._provenance_fields())


@dataclass(frozen=True)
class LearnedCost(ResponseObjective):
    """The learned cost Ĉ_h of a trained :class:`~mpctune.costmodel.CostModel`.

    Parameters
    ----------
    model : CostModel
        Its feature set must be this objective's ``feature_set``.
    uncertainty_penalty : float
        κ ≥ 0 in ``badness = 10 − mean grade + κ·std`` over the ensemble.
    model_id, model_version : str, optional
        Identity to record (default: a digest of the model's bytes, version from its
        provenance if present).
    """

    model: CostModel | None = None
    uncertainty_penalty: float = 0.0
    model_id: str | None = None
    model_version: str | None = None
    _identity: tuple[str, str | None] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.model is None:
            raise InvalidInputError("LearnedCost needs a cost model")
        self.model.check_feature_set(self.feature_set)
        model_id = self.model_id or hashlib.sha256(self.model.to_bytes()).hexdigest()[:16]
        version = self.model_version or _version_of(self.model)
        object.__setattr__(self, "_identity", (model_id, version))

    def score(self, F: FloatArray) -> FloatArray:
        """``CostModel.badness`` with the uncertainty penalty."""
        assert self.model is not None  # checked in __post_init__
        return self.model.badness(F, uncertainty_penalty=self.uncertainty_penalty)

    @property
    def provenance(self) -> ObjectiveProvenance:
        """Provenance of this objective, with the cost model's identity."""
        return ObjectiveProvenance(
            kind="learned",
            name=str(self.model.provenance.get("name", "cost-model")) if self.model else "",
            cost_model_id=self._identity[0],
            cost_model_version=self._identity[1],
            uncertainty_penalty=self.uncertainty_penalty,
            **self._provenance_fields(),
        )


def _version_of(model: CostModel) -> str | None:
    version = model.provenance.get("version")
    return None if version is None else str(version)
