"""A trained cost model: ensemble grade prediction, badness and uncertainty."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from mpctune.conventions import GRADE_MAX, GRADE_MIN
from mpctune.costmodel.artifact import library_versions, pack, unpack
from mpctune.costmodel.featureset import FeatureSetLike, FeatureSetRecord, feature_matrix
from mpctune.costmodel.metrics import SplitMetrics
from mpctune.costmodel.network import EnsembleMLP, Standardiser
from mpctune.errors import FeatureSetMismatchError, InvalidInputError


@runtime_checkable
class FeaturesLike(Protocol):
    """One response's features tagged with their feature set (``mpctune.features.Features``)."""

    @property
    def values(self) -> NDArray[np.float64]: ...

    @property
    def feature_set(self) -> FeatureSetLike: ...


@dataclass(frozen=True)
class GradeScale:
    """Standardisation of grades: ``z = (grade − mean) / scale``, fitted on the training split."""

    mean: float
    scale: float

    @classmethod
    def fit(cls, grades: NDArray[np.float64], weights: NDArray[np.float64]) -> GradeScale:
        """Weighted mean and standard deviation of ``grades`` (n,), scale 1 if constant."""
        w = weights / weights.sum()
        mean = float(w @ grades)
        std = float(np.sqrt(w @ (grades - mean) ** 2))
        return cls(mean=mean, scale=std if std > 1e-9 else 1.0)

    def standardise(self, grades: NDArray[np.float64]) -> NDArray[np.float64]:
        """Grades (n,) → standardised targets (n,)."""
        return (grades - self.mean) / self.scale


@dataclass(frozen=True, eq=False)
class TrainingRecord:
    """The training labels as seen by the finished model (for "predicted vs given" plots).

    Attributes
    ----------
    given, predicted : ndarray, shape (n,)
        Given grades and the ensemble's mean prediction clipped to [0, 10] [grade points].
    split : ndarray of int8, shape (n,)
        0 train, 1 dev, 2 test.
    raters, kinds : ndarray of str, shape (n,)
        Who gave each label and whether it is human or synthetic.
    """

    given: NDArray[np.float64]
    predicted: NDArray[np.float64]
    split: NDArray[np.int8]
    raters: NDArray[np.str_]
    kinds: NDArray[np.str_]


class Prediction(NamedTuple):
    """Ensemble mean and spread of predicted grades, each shape (n,) [grade points]."""

    mean: NDArray[np.float64]
    std: NDArray[np.float64]


@dataclass(frozen=True)
class GradedRange:
    """How far the graded responses reach in each feature.

    Every feature of the catalogue is a cost — a magnitude whose ideal value is 0
    (over/undershoot, settling time, steady-state error, input effort, IAE) — so a response
    beyond the largest value anyone graded is, in that feature, worse than everything graded.
    The networks' tanh units saturate there: without this record every such response would
    score the same, and a tuner working on a plant unlike the one graded (the engine)
    would have nothing to follow.  :meth:`excess` keeps them ordered.

    Attributes
    ----------
    upper : ndarray, shape (l,)
        Largest value of each feature among the human-graded training responses.
    scale : ndarray, shape (l,)
        Their standard deviation (1 where a column is constant).
    """

    upper: NDArray[np.float64]
    scale: NDArray[np.float64]

    @classmethod
    def fit(cls, X: NDArray[np.float64]) -> GradedRange:
        """The range of graded feature vectors ``X`` (n, l), n ≥ 1."""
        std = X.std(axis=0)
        return cls(upper=X.max(axis=0), scale=np.where(std > 1e-9, std, 1.0))

    def excess(self, X: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Σ_j log(1 + max(0, x_j − upper_j) / scale_j)`` per row of ``X`` (n, l), shape
        (n,): 0 inside the graded range, growing without bound (slowly) beyond it."""
        beyond = np.maximum(X - self.upper, 0.0) / self.scale
        return np.asarray(np.log1p(beyond).sum(axis=1), dtype=np.float64)


@dataclass(frozen=True, eq=False)
class CostModel:
    """An ensemble of MLPs mapping response features to the calibrator's grade.

    Build one with :func:`mpctune.costmodel.train_cost_model` or load one with
    :meth:`from_bytes` / :meth:`load`.

    Attributes
    ----------
    state : dict of str to torch.Tensor
        Stacked member weights ``W1 (M, l, 24)``, ``b1 (M, 1, 24)``, ``W2``, ``b2``, ``W3``,
        ``b3`` (as trained, float32; predictions widen them to float64).
    x_scaler : Standardiser
        Feature standardisation fitted on the training split.
    grade_scale : GradeScale
        Grade standardisation of the network's output.
    feature_set : FeatureSetRecord
        Definition of the feature columns the model was trained on.
    metrics : dict of str to SplitMetrics
        ``"train"``, ``"dev"``, ``"test"``.
    provenance : dict
        Seed, config, training-set summary, epochs, library versions (JSON-ready).
    record : TrainingRecord or None
        Given and predicted grades of the training labels.
    graded_range : GradedRange or None
        The human-graded responses' reach (None for artifacts saved before it existed:
        their badness is the networks' alone).
    """

    state: dict[str, torch.Tensor]
    x_scaler: Standardiser
    grade_scale: GradeScale
    feature_set: FeatureSetRecord
    metrics: dict[str, SplitMetrics]
    provenance: dict[str, Any]
    record: TrainingRecord | None = None
    graded_range: GradedRange | None = None
    _net: EnsembleMLP = field(init=False, repr=False)

    def __post_init__(self) -> None:
        M, n_features, _ = self.state["W1"].shape
        net = EnsembleMLP(int(n_features), int(M), dtype=torch.float64)
        net.load_state_dict({k: v.to(torch.float64) for k, v in self.state.items()})
        net.requires_grad_(False)
        object.__setattr__(self, "_net", net)

    @property
    def n_members(self) -> int:
        """Ensemble size M."""
        return self._net.n_members

    @property
    def n_features(self) -> int:
        """Input width l."""
        return self._net.n_features

    def check_feature_set(self, feature_set: FeatureSetLike) -> None:
        """Raise :class:`FeatureSetMismatchError` unless ``feature_set`` is the trained one."""
        if not self.feature_set.matches(feature_set):
            raise FeatureSetMismatchError(
                f"cost model was trained on feature set {self.feature_set.name!r} "
                f"v{self.feature_set.version} {list(self.feature_set.names)}, asked to score "
                f"{feature_set.name!r} v{feature_set.version} {list(feature_set.names)}"
            )

    def _matrix(self, F: ArrayLike | FeaturesLike | Sequence[FeaturesLike]) -> NDArray[np.float64]:
        if isinstance(F, FeaturesLike):
            F = [F]
        if isinstance(F, Sequence) and F and all(isinstance(f, FeaturesLike) for f in F):
            tagged = [f for f in F if isinstance(f, FeaturesLike)]
            for item in tagged:
                self.check_feature_set(item.feature_set)
            F = np.vstack([np.asarray(item.values, dtype=np.float64) for item in tagged])
        X = np.asarray(F, dtype=np.float64)
        return feature_matrix(X[None, :] if X.ndim == 1 else X, n_features=self.n_features)

    def predict_members(
        self, F: ArrayLike | FeaturesLike | Sequence[FeaturesLike]
    ) -> NDArray[np.float64]:
        """Every member's predicted grade.

        Parameters
        ----------
        F : array_like, shape (n, l) or (l,), or Features object(s)
            Feature vectors; ``Features`` objects are checked against the model's feature set.

        Returns
        -------
        ndarray, shape (M, n)
            Predicted grades [grade points]; not clipped to [0, 10], so the ranking stays
            strict far outside the graded range.
        """
        X = torch.from_numpy(self.x_scaler.apply(self._matrix(F)))
        with torch.no_grad():
            z = self._net(X).numpy()
        return np.asarray(self.grade_scale.mean + self.grade_scale.scale * z, dtype=np.float64)

    def predict_grade(
        self, F: ArrayLike | FeaturesLike | Sequence[FeaturesLike]
    ) -> NDArray[np.float64]:
        """Ensemble-mean predicted grade, shape (n,) [grade points, higher is better]."""
        return np.asarray(self.predict_members(F).mean(axis=0), dtype=np.float64)

    def predict_with_uncertainty(
        self, F: ArrayLike | FeaturesLike | Sequence[FeaturesLike]
    ) -> Prediction:
        """Ensemble mean and spread of predicted grades, each shape (n,) [grade points].

        ``mean`` is the unclipped mean of the members (as :meth:`predict_grade`); ``std`` is
        the standard deviation (ddof 0) of the members' grades clipped to the scale [0, 10]:
        members that agree a response is worse than 0 do not disagree about its grade, however
        far below 0 each extrapolates.
        """
        members = self.predict_members(F)
        on_scale = np.clip(members, GRADE_MIN, GRADE_MAX)
        return Prediction(mean=members.mean(axis=0), std=on_scale.std(axis=0))

    def badness(
        self,
        F: ArrayLike | FeaturesLike | Sequence[FeaturesLike],
        *,
        uncertainty_penalty: float = 0.0,
    ) -> NDArray[np.float64]:
        """Learned cost Ĉ_h = 10 − mean grade + κ·std + excess, shape (n,); lower is better.

        ``excess`` (:meth:`GradedRange.excess`) is 0 for responses within the reach of the
        graded ones and orders those beyond it, where the networks are flat: further beyond
        is worse.

        Parameters
        ----------
        F : array_like, shape (n, l) or (l,), or Features object(s)
            Feature vectors.
        uncertainty_penalty : float
            κ ≥ 0: penalise responses the ensemble disagrees on (keeps a tuner where the
            model has evidence).
        """
        X = self._matrix(F)
        mean, std = self.predict_with_uncertainty(X)
        cost = GRADE_MAX - mean + uncertainty_penalty * std
        if self.graded_range is not None:
            cost = cost + self.graded_range.excess(X)
        return np.asarray(cost, dtype=np.float64)

    def to_bytes(self) -> bytes:
        """The self-describing artifact (see :mod:`mpctune.costmodel.artifact`).

        It holds the member weights, the scalers, the feature-set definition, the metrics,
        the provenance (seed, config, training-set summary, library versions) and the
        training record.
        """
        tensors: dict[str, torch.Tensor | NDArray[Any]] = {
            f"net.{k}": v for k, v in self.state.items()
        }
        tensors["x_scaler.mean"] = self.x_scaler.mean
        tensors["x_scaler.scale"] = self.x_scaler.scale
        if self.graded_range is not None:
            tensors["graded_range.upper"] = self.graded_range.upper
            tensors["graded_range.scale"] = self.graded_range.scale
        meta: dict[str, Any] = {
            "grade_scale": {"mean": self.grade_scale.mean, "scale": self.grade_scale.scale},
            "feature_set": self.feature_set.to_dict(),
            "metrics": {k: m.to_dict() for k, m in self.metrics.items()},
            "provenance": self.provenance,
            "saved_with": library_versions(),
        }
        if self.record is not None:
            for name in ("given", "predicted", "split"):
                tensors[f"record.{name}"] = getattr(self.record, name)
            meta["record"] = {
                "raters": self.record.raters.tolist(),
                "kinds": self.record.kinds.tolist(),
            }
        return pack(tensors, meta)

    @classmethod
    def from_bytes(cls, data: bytes, *, feature_set: FeatureSetLike | None = None) -> CostModel:
        """Load an artifact; with ``feature_set``, fail unless the model was trained on it.

        Raises
        ------
        FeatureSetMismatchError
            The artifact's feature set differs from ``feature_set``.
        InvalidInputError
            The bytes are not a cost-model artifact of a known format version.
        """
        tensors, meta = unpack(data)
        try:
            model = cls._from_parts(tensors, meta)
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise InvalidInputError(f"cost-model artifact is incomplete: {exc}") from exc
        if feature_set is not None:
            model.check_feature_set(feature_set)
        return model

    @classmethod
    def _from_parts(cls, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> CostModel:
        record = None
        if "record" in meta:
            record = TrainingRecord(
                given=tensors["record.given"].numpy(),
                predicted=tensors["record.predicted"].numpy(),
                split=tensors["record.split"].numpy(),
                raters=np.asarray(meta["record"]["raters"], dtype=np.str_),
                kinds=np.asarray(meta["record"]["kinds"], dtype=np.str_),
            )
        graded_range = None
        if "graded_range.upper" in tensors:
            graded_range = GradedRange(
                upper=tensors["graded_range.upper"].numpy(),
                scale=tensors["graded_range.scale"].numpy(),
            )
        return cls(
            state={k[4:]: v for k, v in tensors.items() if k.startswith("net.")},
            x_scaler=Standardiser(
                mean=tensors["x_scaler.mean"].numpy(), scale=tensors["x_scaler.scale"].numpy()
            ),
            grade_scale=GradeScale(**meta["grade_scale"]),
            feature_set=FeatureSetRecord.from_dict(meta["feature_set"]),
            metrics={k: SplitMetrics.from_dict(v) for k, v in meta["metrics"].items()},
            provenance=dict(meta["provenance"]),
            record=record,
            graded_range=graded_range,
        )

    def save(self, path: str | Path) -> Path:
        """Write the artifact to ``path`` and return it."""
        target = Path(path)
        target.write_bytes(self.to_bytes())
        return target

    @classmethod
    def load(cls, path: str | Path, *, feature_set: FeatureSetLike | None = None) -> CostModel:
        """Read an artifact written by :meth:`save` (see :meth:`from_bytes`)."""
        return cls.from_bytes(Path(path).read_bytes(), feature_set=feature_set)
