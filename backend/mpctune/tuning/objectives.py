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

Failed responses score badly: the features already penalise unsettled outputs continuously
(``mpctune.features``); oscillating or stalled responses, and simulations that raise, score at
least ``failure_cost`` (10 = the worst grade's badness).
"""

from __future__ import annotations

import hashlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import MpctuneError
from mpctune.features import EXTENDED, Features, FeatureSet, response_features
from mpctune.mpc import Weights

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
        Plant simulated (``"airpath4"`` or ``"wahlstrom"``).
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
    """

    kind: str
    name: str
    plant: str
    feature_set: str
    cost_model_id: str | None = None
    cost_model_version: str | None = None
    uncertainty_penalty: float = 0.0
    failure_cost: float = WORST_BADNESS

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
class _ResponseObjective(ABC):
    """Simulate, extract features, score; subclasses define :meth:`score`."""

    plant: str = "airpath4"
    feature_set: FeatureSet = EXTENDED
    failure_cost: float = WORST_BADNESS
    horizon: int = 20

    def __call__(self, region: Any, weights: Sequence[Weights]) -> FloatArray:
        """Costs of ``weights`` in ``region``, shape (len(weights),)."""
        features = self.features(region, weights)
        ok = [f is not None for f in features]
        costs = np.full(len(weights), self.failure_cost + 1.0)
        if any(ok):
            F = np.vstack([f.values for f in features if f is not None])
            costs[np.asarray(ok)] = self.score(F)
        hard = np.array([f is not None and _hard_failure(f) for f in features], dtype=bool)
        return np.where(hard, np.maximum(costs, self.failure_cost), costs)

    def features(self, region: Any, weights: Sequence[Weights]) -> list[Features | None]:
        """Features of each candidate's step response (``None`` where simulation raised)."""
        responses = self._simulate(region, weights)
        return [None if r is None else response_features(r, self.feature_set) for r in responses]

    def _simulate(self, region: Any, weights: Sequence[Weights]) -> list[Any]:
        from mpctune.sim import step_response, step_responses

        try:
            return list(
                step_responses(
                    [region] * len(weights), list(weights), plant=self.plant, horizon=self.horizon
                )
            )
        except MpctuneError:
            # One bad candidate must not sink the batch: retry one by one, mark failures.
            out: list[Any] = []
            for w in weights:
                try:
                    out.append(step_response(region, w, plant=self.plant, horizon=self.horizon))
                except MpctuneError:
                    out.append(None)
            return out

    @abstractmethod
    def score(self, F: FloatArray) -> FloatArray:
        """Cost of feature vectors ``(n, l) -> (n,)``."""

    def _feature_set_label(self) -> str:
        return f"{self.feature_set.name} v{self.feature_set.version}"


def _hard_failure(features: Features) -> bool:
    failure = features.failure
    return failure is not None and failure.unacceptable


@dataclass(frozen=True)
class FeatureCost(_ResponseObjective):
    """A given cost function of the response features (e.g. a calibrator's true cost).

    Parameters
    ----------
    cost : callable
        ``(n, l) -> (n,)`` feature cost, lower is better; must be picklable to run in
        worker processes (a bound method of a frozen object is).
    name : str
        Name recorded in the provenance.
    plant, feature_set, failure_cost, horizon
        As in the module docstring.
    """

    cost: FeatureScore | None = None
    name: str = "given"

    def score(self, F: FloatArray) -> FloatArray:
        """Apply the given cost."""
        if self.cost is None:
            raise MpctuneError("FeatureCost needs a cost function")
        return np.asarray(self.cost(F), dtype=np.float64).reshape(len(F))

    @property
    def provenance(self) -> ObjectiveProvenance:
        """Provenance of this objective."""
        return ObjectiveProvenance(
            kind="given",
            name=self.name,
            plant=self.plant,
            feature_set=self._feature_set_label(),
            failure_cost=self.failure_cost,
        )


@dataclass(frozen=True)
class LearnedCost(_ResponseObjective):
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
        if self.model is None:
            raise MpctuneError("LearnedCost needs a cost model")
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
            plant=self.plant,
            feature_set=self._feature_set_label(),
            cost_model_id=self._identity[0],
            cost_model_version=self._identity[1],
            uncertainty_penalty=self.uncertainty_penalty,
            failure_cost=self.failure_cost,
        )


def _version_of(model: CostModel) -> str | None:
    version = model.provenance.get("version")
    return None if version is None else str(version)
