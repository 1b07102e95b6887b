"""What the calibrators have been shown and what they answered, per region.

A :class:`Ledger` is the campaign's memory: every response put in front of a calibrator (its
region, weights, features, the round and why it was shown), every grade and every pairwise
comparison.  It turns into the cost model's training data (:meth:`Ledger.labels`,
:meth:`Ledger.comparisons`) and round-trips through JSON, so a campaign survives a restart.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpctune.costmodel import Comparisons, FeatureSetLike, LabelSet
from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights

FloatArray = NDArray[np.float64]
OUTCOMES = ("a", "b", "tie")


@dataclass(frozen=True, eq=False)
class ShownResponse:
    """One response shown to calibrators: ``key`` is its id in the ledger (and trajectory id)."""

    key: int
    region_index: int
    weights: Weights
    features: FloatArray
    round: int
    source: str


@dataclass(frozen=True)
class GradeAnswer:
    """A grade (0–10) of response ``key`` by ``rater`` in ``round``."""

    key: int
    grade: float
    rater: str
    round: int


@dataclass(frozen=True)
class ComparisonAnswer:
    """``outcome`` ("a", "b", "tie") of response ``key_a`` against ``key_b``."""

    key_a: int
    key_b: int
    outcome: str
    rater: str
    round: int


@dataclass
class Ledger:
    """Responses shown, grades and comparisons of a campaign (mutable, append-only)."""

    responses: dict[int, ShownResponse] = field(default_factory=dict)
    grades: list[GradeAnswer] = field(default_factory=list)
    comparisons_given: list[ComparisonAnswer] = field(default_factory=list)

    @property
    def n_answers(self) -> int:
        """Grades plus comparisons given so far (the campaign's budget unit)."""
        return len(self.grades) + len(self.comparisons_given)

    def add_response(
        self, region_index: int, weights: Weights, features: FloatArray, *, round: int, source: str
    ) -> int:
        """Record a response about to be shown; returns its key."""
        F = np.asarray(features, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(F)):
            raise InvalidInputError("features of a shown response must be finite")
        key = len(self.responses)
        self.responses[key] = ShownResponse(key, int(region_index), weights, F, round, source)
        return key

    def _known(self, key: int) -> None:
        if key not in self.responses:
            raise InvalidInputError(f"no shown response {key}")

    def add_grade(self, key: int, grade: float, *, rater: str, round: int) -> None:
        """Record a grade of a shown response."""
        self._known(key)
        if not 0.0 <= grade <= 10.0:
            raise InvalidInputError(f"grade must lie in [0, 10], got {grade}")
        self.grades.append(GradeAnswer(key, float(grade), rater, round))

    def add_comparison(
        self, key_a: int, key_b: int, outcome: str, *, rater: str, round: int
    ) -> None:
        """Record a comparison of two shown responses."""
        self._known(key_a)
        self._known(key_b)
        if key_a == key_b or outcome not in OUTCOMES:
            raise InvalidInputError(f"bad comparison {key_a} vs {key_b}: {outcome!r}")
        self.comparisons_given.append(ComparisonAnswer(key_a, key_b, outcome, rater, round))

    def in_region(self, region_index: int) -> list[ShownResponse]:
        """Responses shown for one region, oldest first."""
        return [r for r in self.responses.values() if r.region_index == region_index]

    def grades_of(self, key: int) -> list[float]:
        """Every grade given to response ``key``."""
        return [g.grade for g in self.grades if g.key == key]

    def labels(self, feature_set: FeatureSetLike | None = None) -> LabelSet | None:
        """The grades as a :class:`LabelSet` (trajectory id = response key), None if none."""
        if not self.grades:
            return None
        return LabelSet(
            np.vstack([self.responses[g.key].features for g in self.grades]),
            [g.grade for g in self.grades],
            raters=[g.rater for g in self.grades],
            trajectory_ids=[g.key for g in self.grades],
            feature_set=feature_set,
        )

    def comparisons(self) -> Comparisons | None:
        """The comparisons over the shown responses (row ``k`` = response ``k``), or None."""
        if not self.comparisons_given:
            return None
        keys = sorted(self.responses)
        return Comparisons(
            np.vstack([self.responses[k].features for k in keys]),
            [(c.key_a, c.key_b) for c in self.comparisons_given],
            [c.outcome for c in self.comparisons_given],
            raters=[c.rater for c in self.comparisons_given],
            trajectory_ids=keys,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (weights as nested lists)."""
        return {
            "responses": [
                {
                    "key": r.key,
                    "region": r.region_index,
                    "weights": r.weights.to_dict(),
                    "features": r.features.tolist(),
                    "round": r.round,
                    "source": r.source,
                }
                for r in self.responses.values()
            ],
            "grades": [g.__dict__ for g in self.grades],
            "comparisons": [c.__dict__ for c in self.comparisons_given],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Ledger:
        """Inverse of :meth:`to_dict`."""
        ledger = cls()
        for r in data["responses"]:
            weights = Weights.from_dict(r["weights"])
            ledger.responses[int(r["key"])] = ShownResponse(
                int(r["key"]),
                int(r["region"]),
                weights,
                np.asarray(r["features"], dtype=np.float64),
                int(r["round"]),
                str(r["source"]),
            )
        ledger.grades = [GradeAnswer(**g) for g in data["grades"]]
        ledger.comparisons_given = [ComparisonAnswer(**c) for c in data["comparisons"]]
        return ledger
