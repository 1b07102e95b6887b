"""Graded responses and pairwise preferences: the training data of a cost model.

A :class:`LabelSet` holds absolute grades (0–10, higher is better) of responses described
by their feature vectors; a :class:`Comparisons` holds "A better than B / B better than A /
tie" judgements between responses.  Both are validated on construction, so a model is never
trained on NaN features, grades out of range or arrays of mismatched length.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.conventions import GRADE_MAX as GRADE_MAX  # re-exported (was defined here)
from mpctune.conventions import GRADE_MIN as GRADE_MIN
from mpctune.costmodel.featureset import FeatureSetLike, FeatureSetRecord, feature_matrix
from mpctune.errors import InvalidInputError

KINDS = ("human", "synthetic")
OUTCOMES = ("a", "b", "tie")

Kind = Literal["human", "synthetic"]
Outcome = Literal["a", "b", "tie"]


def _per_row(values: ArrayLike | None, n: int, what: str, default: Any, dtype: Any) -> NDArray[Any]:
    if values is None:
        values = [default] * n
    arr = np.asarray(values, dtype=dtype)
    if arr.ndim == 0:
        arr = np.asarray([arr.item()] * n, dtype=dtype)
    if arr.shape != (n,):
        raise InvalidInputError(f"{what} must have shape ({n},), got {arr.shape}")
    return arr


def _check_choice(values: NDArray[np.str_], allowed: tuple[str, ...], what: str) -> None:
    unknown = sorted(set(values.tolist()) - set(allowed))
    if unknown:
        raise InvalidInputError(f"{what} must be one of {allowed}, got {unknown}")


@dataclass(frozen=True, eq=False)
class LabelSet:
    """Absolute grades of responses, with who gave them and how much they count.

    Parameters
    ----------
    features : array_like, shape (n, l)
        Feature vectors of the graded responses (finite).
    grades : array_like, shape (n,)
        Grades in [0, 10], higher is better.
    raters : array_like of str, shape (n,), optional
        Who gave each grade (user id or calibrator name); default ``"unknown"``.
    kinds : array_like of {"human", "synthetic"}, shape (n,), optional
        Given by a calibrator or synthesised by a modelled expert; default ``"human"``.
    weights : array_like, shape (n,), optional
        Non-negative sample weights in the regression loss; default 1.
    trajectory_ids : array_like of int, shape (n,), optional
        Which response each grade is of; repeats of one response share an id and are kept in
        the same train/dev/test split.  Negative or missing: a response of its own.
    feature_set : FeatureSetLike, optional
        The definition of the feature columns; default anonymous ``f0 … f{l-1}``.

    Raises
    ------
    InvalidInputError
        Empty set, NaN/inf features, grades outside [0, 10], negative weights, unknown kinds
        or per-row arrays whose length differs from the number of rows.
    """

    features: NDArray[np.float64]
    grades: NDArray[np.float64]
    raters: NDArray[np.str_]
    kinds: NDArray[np.str_]
    weights: NDArray[np.float64]
    trajectory_ids: NDArray[np.int64]
    feature_set: FeatureSetRecord

    def __init__(
        self,
        features: ArrayLike,
        grades: ArrayLike,
        *,
        raters: ArrayLike | None = None,
        kinds: ArrayLike | None = None,
        weights: ArrayLike | None = None,
        trajectory_ids: ArrayLike | None = None,
        feature_set: FeatureSetLike | None = None,
    ) -> None:
        F = feature_matrix(features)
        n, n_features = F.shape
        g = _per_row(grades, n, "grades", np.nan, np.float64)
        if not np.all(np.isfinite(g)):
            raise InvalidInputError("grades must be finite numbers")
        if np.any((g < GRADE_MIN) | (g > GRADE_MAX)):
            raise InvalidInputError(
                f"grades must lie in [{GRADE_MIN:g}, {GRADE_MAX:g}], got range "
                f"[{g.min():g}, {g.max():g}]"
            )
        r = _per_row(raters, n, "raters", "unknown", np.str_)
        k = _per_row(kinds, n, "kinds", "human", np.str_)
        _check_choice(k, KINDS, "kinds")
        w = _per_row(weights, n, "weights", 1.0, np.float64)
        if not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise InvalidInputError("weights must be finite, non-negative and not all zero")
        t = _per_row(trajectory_ids, n, "trajectory_ids", -1, np.int64)
        record = (
            FeatureSetRecord.anonymous(n_features)
            if feature_set is None
            else FeatureSetRecord.of(feature_set)
        )
        if len(record.names) != n_features:
            raise InvalidInputError(
                f"feature set {record.name!r} has {len(record.names)} features, "
                f"the matrix has {n_features} columns"
            )
        for name, value in (("features", F), ("grades", g), ("raters", r), ("kinds", k)):
            object.__setattr__(self, name, value)
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "trajectory_ids", t)
        object.__setattr__(self, "feature_set", record)

    def __len__(self) -> int:
        return int(self.grades.shape[0])

    @property
    def n_features(self) -> int:
        """Number of feature columns ``l``."""
        return int(self.features.shape[1])

    def subset(self, mask: ArrayLike) -> LabelSet:
        """The labels selected by a boolean mask or an index array (raises if empty)."""
        idx = np.asarray(mask)
        if idx.dtype == bool and idx.shape != (len(self),):
            raise InvalidInputError(f"mask must have shape ({len(self)},), got {idx.shape}")
        return LabelSet(
            self.features[idx],
            self.grades[idx],
            raters=self.raters[idx],
            kinds=self.kinds[idx],
            weights=self.weights[idx],
            trajectory_ids=self.trajectory_ids[idx],
            feature_set=self.feature_set,
        )

    def select_raters(self, raters: Iterable[str], *, keep_synthetic: bool = True) -> LabelSet:
        """Only the grades of the named raters (and, by default, all synthetic labels)."""
        wanted = np.isin(self.raters, list(raters))
        if keep_synthetic:
            wanted |= self.kinds == "synthetic"
        if not wanted.any():
            raise InvalidInputError(f"no labels from raters {sorted(set(raters))}")
        return self.subset(wanted)

    def concat(self, other: LabelSet) -> LabelSet:
        """Both label sets as one (same feature set required)."""
        if not self.feature_set.matches(other.feature_set):
            raise InvalidInputError("cannot concatenate labels of different feature sets")
        return LabelSet(
            np.vstack([self.features, other.features]),
            np.concatenate([self.grades, other.grades]),
            raters=np.concatenate([self.raters, other.raters]),
            kinds=np.concatenate([self.kinds, other.kinds]),
            weights=np.concatenate([self.weights, other.weights]),
            trajectory_ids=np.concatenate([self.trajectory_ids, other.trajectory_ids]),
            feature_set=self.feature_set,
        )

    def summary(self) -> dict[str, Any]:
        """JSON-ready description: counts per kind and rater, grade range and mean."""
        raters, counts = np.unique(self.raters[self.kinds == "human"], return_counts=True)
        return {
            "n_labels": len(self),
            "n_human": int(np.sum(self.kinds == "human")),
            "n_synthetic": int(np.sum(self.kinds == "synthetic")),
            "n_trajectories": int(np.unique(self.trajectory_ids[self.trajectory_ids >= 0]).size),
            "raters": {str(r): int(c) for r, c in zip(raters, counts, strict=True)},
            "grade_min": float(self.grades.min()),
            "grade_max": float(self.grades.max()),
            "grade_mean": float(self.grades.mean()),
            "weight_total": float(self.weights.sum()),
        }


@dataclass(frozen=True, eq=False)
class Comparisons:
    """Pairwise preferences between responses: A better, B better, or a tie.

    Parameters
    ----------
    features : array_like, shape (m, l)
        Feature vectors of the compared responses.
    pairs : array_like of int, shape (k, 2)
        Row indices ``(a, b)`` into ``features``.
    outcomes : array_like of {"a", "b", "tie"}, shape (k,)
        Which response of each pair the rater found better.
    raters : array_like of str, shape (k,), optional
        Who judged each pair; default ``"unknown"``.
    trajectory_ids : array_like of int, shape (m,), optional
        Response ids of the rows of ``features``, to keep a comparison out of training when
        one of its responses is held out; negative or missing: no grade shares it.

    Attributes
    ----------
    linked_to_labels : bool
        True when made by :meth:`on_labels`: row ``i`` of ``features`` is label ``i``.

    Raises
    ------
    InvalidInputError
        No pairs, a pair of a response with itself, indices out of range, unknown outcomes or
        mismatched lengths.
    """

    features: NDArray[np.float64]
    pairs: NDArray[np.int64]
    outcomes: NDArray[np.str_]
    raters: NDArray[np.str_]
    trajectory_ids: NDArray[np.int64]
    linked_to_labels: bool

    def __init__(
        self,
        features: ArrayLike,
        pairs: ArrayLike,
        outcomes: ArrayLike,
        *,
        raters: ArrayLike | None = None,
        trajectory_ids: ArrayLike | None = None,
    ) -> None:
        F = feature_matrix(features)
        P = np.asarray(pairs, dtype=np.int64)
        if P.ndim != 2 or P.shape[1] != 2 or P.shape[0] == 0:
            raise InvalidInputError(f"pairs must be a non-empty (k, 2) array, got {P.shape}")
        if np.any(P < 0) or np.any(F.shape[0] <= P):
            raise InvalidInputError(f"pair indices must lie in [0, {F.shape[0]})")
        if np.any(P[:, 0] == P[:, 1]):
            raise InvalidInputError("a response cannot be compared with itself")
        k = P.shape[0]
        o = _per_row(outcomes, k, "outcomes", "", np.str_)
        _check_choice(o, OUTCOMES, "outcomes")
        object.__setattr__(self, "features", F)
        object.__setattr__(self, "pairs", P)
        object.__setattr__(self, "outcomes", o)
        object.__setattr__(self, "raters", _per_row(raters, k, "raters", "unknown", np.str_))
        ids = _per_row(trajectory_ids, F.shape[0], "trajectory_ids", -1, np.int64)
        object.__setattr__(self, "trajectory_ids", ids)
        object.__setattr__(self, "linked_to_labels", False)

    @classmethod
    def on_labels(
        cls,
        labels: LabelSet,
        pairs: ArrayLike,
        outcomes: ArrayLike,
        *,
        raters: ArrayLike | None = None,
    ) -> Comparisons:
        """Comparisons between rows of a label set (sharing its features and trajectory ids)."""
        comparisons = cls(
            labels.features,
            pairs,
            outcomes,
            raters=raters,
            trajectory_ids=labels.trajectory_ids,
        )
        object.__setattr__(comparisons, "linked_to_labels", True)
        return comparisons

    def __len__(self) -> int:
        return int(self.pairs.shape[0])

    def targets(self) -> NDArray[np.float64]:
        """Probability that A is better: 1 for "a", 0 for "b", 0.5 for a tie; shape (k,)."""
        return np.where(self.outcomes == "a", 1.0, np.where(self.outcomes == "b", 0.0, 0.5))
