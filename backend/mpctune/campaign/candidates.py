"""The responses a round can choose from, per region, scored by the cost model.

After a tuning run, each region offers its tuned weights, the best weights of every restart
and the restarts' starting points (the search path), plus local alternatives: the tuned
weights moved a fixed distance along random directions in log coordinates (a relative change
of the eigenvalues).  :func:`region_candidates` simulates them all and scores every response
with the ensemble — mean and spread — so the round logic can choose among them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpctune.costmodel import CostModel
from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights
from mpctune.tuning import DEFAULT, TuningRun, random_block_direction

FloatArray = NDArray[np.float64]

#: Distances [log-coordinate Frobenius norm] of the local alternatives around the optimum.
LOCAL_STEPS = (0.25, 0.6)


@dataclass(frozen=True, eq=False)
class RegionCandidates:
    """Candidate responses of one region and the model's view of them.

    Attributes
    ----------
    region_index : int
        Region 0..11.
    weights : tuple of Weights
        n candidate tunings (entry 0 is the tuned result when built from a run).
    features : ndarray, shape (n, l)
        Features of their step responses.
    sources : tuple of str
        Why each is a candidate: ``"tuned"``, ``"restart"``, ``"start"``, ``"local"``.
    mean, std : ndarray, shape (n,)
        Ensemble mean and spread of the predicted grade [grade points].
    """

    region_index: int
    weights: tuple[Weights, ...]
    features: FloatArray
    sources: tuple[str, ...]
    mean: FloatArray
    std: FloatArray

    def __post_init__(self) -> None:
        n = len(self.weights)
        if n == 0:
            raise InvalidInputError(f"region {self.region_index} has no candidates")
        shapes = (self.features.shape[0], len(self.sources), self.mean.size, self.std.size)
        if any(s != n for s in shapes):
            raise InvalidInputError(f"candidate arrays of region {self.region_index} differ")

    def __len__(self) -> int:
        return len(self.weights)

    @classmethod
    def scored(
        cls,
        region_index: int,
        weights: Sequence[Weights],
        features: FloatArray,
        sources: Sequence[str],
        model: CostModel,
    ) -> RegionCandidates:
        """Candidates with the model's mean and spread filled in."""
        F = np.asarray(features, dtype=np.float64)
        mean, std = model.predict_with_uncertainty(F)
        return cls(region_index, tuple(weights), F, tuple(sources), mean, std)

    def subset(self, keep: Sequence[bool] | NDArray[np.bool_]) -> RegionCandidates:
        """The candidates where ``keep`` is true (at least one)."""
        mask = np.asarray(keep, dtype=bool)
        if mask.shape != (len(self),) or not mask.any():
            raise InvalidInputError(f"region {self.region_index}: keep one candidate at least")
        idx = np.flatnonzero(mask)
        return RegionCandidates(
            self.region_index,
            tuple(self.weights[i] for i in idx),
            self.features[idx],
            tuple(self.sources[i] for i in idx),
            self.mean[idx],
            self.std[idx],
        )

    def rescored(self, model: CostModel) -> RegionCandidates:
        """The same candidates scored by another model."""
        return RegionCandidates.scored(
            self.region_index, self.weights, self.features, self.sources, model
        )


def safe_candidates(
    cands: RegionCandidates,
    region: Any,
    objective: Callable[[Any, Sequence[Weights]], FloatArray],
    *,
    tolerance: float = 0.5,
) -> RegionCandidates:
    """The candidates no worse than the tuned result (entry 0) under the tune's objective.

    With a plant set the calibrators still see design-model responses, but a candidate that
    the set's objective scores worse than the tuned result by more than ``tolerance`` —
    one that fails, or loses to the default weights, on another plant of the set — is
    neither shown nor delivered.  The tuned result always stays.
    """
    costs = np.asarray(objective(region, list(cands.weights)), dtype=np.float64)
    keep = costs <= costs[0] + tolerance
    keep[0] = True
    return cands.subset(keep)


def path_weights(
    run: TuningRun, rng: np.random.Generator, *, n_local: int = 6
) -> dict[int, tuple[list[Weights], list[str]]]:
    """Per region: tuned weights, restart bests, restart starts and ``n_local`` local moves."""
    space = DEFAULT.space()
    out: dict[int, tuple[list[Weights], list[str]]] = {}
    for result in run.regions:
        weights, sources = [result.weights], ["tuned"]
        for restart in result.restarts:
            if restart.weights != result.weights:
                weights.append(restart.weights)
                sources.append("restart")
            weights.append(restart.start.weights)
            sources.append("start")
        X = space.to_params((result.weights.P, result.weights.Q, result.weights.R))
        for j in range(n_local):
            M = random_block_direction(space.sizes, rng)
            norm = np.sqrt(sum(float(np.sum(m * m)) for m in M))
            step = LOCAL_STEPS[j % len(LOCAL_STEPS)] / norm
            moved = space.project(tuple(x + step * m for x, m in zip(X, M, strict=True)))
            weights.append(Weights(*space.to_weights(moved)))
            sources.append("local")
        out[result.region_index] = (weights, sources)
    return out


def region_candidates(
    run: TuningRun,
    regions: Sequence[Any],
    model: CostModel,
    rng: np.random.Generator,
    *,
    n_local: int = 6,
    n_jobs: int = 1,
) -> list[RegionCandidates]:
    """Simulate and score each region's candidates (:func:`path_weights`) on the design model.

    Candidates whose simulation fails are dropped (the tuned result never fails: the tuner
    scored it).
    """
    from mpctune.features import EXTENDED, feature_matrix
    from mpctune.sim import step_responses

    by_index = {int(r.index): r for r in regions}
    plan = path_weights(run, rng, n_local=n_local)
    owners = [i for i, (w, _) in plan.items() for _ in w]
    flat = [w for ws, _ in plan.values() for w in ws]
    responses = step_responses([by_index[i] for i in owners], flat, n_jobs=n_jobs)
    F = feature_matrix(responses, EXTENDED)
    out, row = [], 0
    for index, (weights, sources) in plan.items():
        rows = F[row : row + len(weights)]
        row += len(weights)
        ok = np.all(np.isfinite(rows), axis=1)
        out.append(
            RegionCandidates.scored(
                index,
                [w for w, k in zip(weights, ok, strict=True) if k],
                rows[ok],
                [s for s, k in zip(sources, ok, strict=True) if k],
                model,
            )
        )
    return out
