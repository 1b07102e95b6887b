"""Query selection (active learning): what a calibrator should grade next.

- :func:`select_queries` — with a cost-model ensemble: the candidates where the members
  disagree most (largest predictive standard deviation ``std_i``), weighted by how
  representative they are of the pool (``ρ_i``, :func:`~mpctune.expert.feature_space.
  density_weight`; uncertainty alone picks isolated outliers, which teach a model little
  about the responses it will score) and kept diverse by a greedy max-min rule.  Among the
  ``max(shortlist·k, 32)`` candidates of largest ``std_i·ρ_i^β``, each pick maximises
  ``std_i·ρ_i^β·(1 − exp(−d_i/d₀))``, where ``d_i`` is the distance to the nearest already
  chosen or labelled response and ``d₀`` the typical nearest-neighbour spacing: the best
  candidate comes first, near-duplicates of chosen ones are pushed down.  (Rankings longer
  than 256 continue in the order of that score after the 256th pick.)
- :func:`cold_start` — before any model exists: the pool rows nearest to the centres of a
  k-means clustering of the typical (non-outlying) candidates, representative and spread
  over the pool's dense parts.

Distances are taken in robustly scaled feature space (:mod:`mpctune.expert.feature_space`).
- :func:`mix_probes` — repeated probes: each slot of a batch is, with probability
  ``rate``, replaced by an already graded response (no repeats within a batch), so a
  calibrator's self-consistency can be measured.
- :func:`next_queries` — all three together, with an optional region restriction.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.expert.feature_space import (
    density_weight,
    nearest_distance,
    neighbour_distance,
    representatives,
    robust_scale,
    typical_spacing,
)

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_MIN_SHORTLIST = 32
_GREEDY_LIMIT = 256  # picks made one by one; longer rankings continue by score
_TYPICAL_PERCENTILE = 90.0  # cold start: candidates up to this neighbour-distance percentile


class DisagreementModel(Protocol):
    """What query selection needs of a cost model: an ensemble mean and spread."""

    def predict_with_uncertainty(self, F: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Predicted grade (n,) and the members' standard deviation (n,)."""
        ...


@dataclass(frozen=True)
class Query:
    """One item to show: ``index`` into the pool, ``probe`` True for a repeated probe."""

    index: int
    probe: bool = False


def _pool(pool_F: ArrayLike) -> FloatArray:
    F = np.asarray(pool_F, dtype=np.float64)
    if F.ndim != 2 or F.shape[0] == 0:
        raise InvalidInputError(f"pool features must be a non-empty (n, l) matrix, got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise InvalidInputError("pool features contain NaN or inf")
    return F


def _labelled(labelled_F: ArrayLike | None, n_features: int) -> FloatArray:
    if labelled_F is None:
        return np.zeros((0, n_features))
    L = np.asarray(labelled_F, dtype=np.float64)
    if L.size == 0:
        return np.zeros((0, n_features))
    L = _pool(L)
    if L.shape[1] != n_features:
        raise InvalidInputError(f"labelled features need {n_features} columns, got {L.shape}")
    return L


def eligible_indices(
    n: int,
    *,
    pool_regions: ArrayLike | None = None,
    region: int | Sequence[int] | None = None,
    exclude: Sequence[int] = (),
) -> IntArray:
    """Pool indices allowed: in ``region`` (one or several) and not in ``exclude``."""
    mask = np.ones(n, dtype=bool)
    if region is not None:
        if pool_regions is None:
            raise InvalidInputError("a region restriction needs pool_regions")
        regions = np.asarray(pool_regions)
        if regions.shape != (n,):
            raise InvalidInputError(f"pool_regions must have shape ({n},)")
        mask &= np.isin(regions, np.atleast_1d(np.asarray(region)))
    mask[np.asarray(list(exclude), dtype=np.int64)] = False
    return np.flatnonzero(mask)


def _greedy_diverse(
    Z: FloatArray, std: FloatArray, labelled: FloatArray, k: int, rng: np.random.Generator
) -> list[int]:
    d = nearest_distance(Z, labelled)
    d0 = typical_spacing(Z, rng)
    jitter = 1e-12 * rng.random(Z.shape[0])  # random tie-breaks, reproducible by seed
    taken = np.zeros(Z.shape[0], dtype=bool)
    chosen: list[int] = []
    k = min(k, Z.shape[0])
    for _ in range(min(k, _GREEDY_LIMIT)):
        score = np.where(taken, -np.inf, std * (1.0 - np.exp(-d / d0)) + jitter)
        i = int(np.argmax(score))
        chosen.append(i)
        taken[i] = True
        d = np.minimum(d, np.linalg.norm(Z - Z[i], axis=1))
    if k > len(chosen):  # long rankings: the rest by their score after the greedy part
        score = np.where(taken, -np.inf, std * (1.0 - np.exp(-d / d0)) + jitter)
        chosen.extend(np.argsort(-score, kind="stable")[: k - len(chosen)].tolist())
    return chosen


def select_queries(
    pool_F: ArrayLike,
    ensemble: DisagreementModel,
    k: int,
    rng: np.random.Generator,
    *,
    pool_regions: ArrayLike | None = None,
    region: int | Sequence[int] | None = None,
    exclude: Sequence[int] = (),
    labelled_F: ArrayLike | None = None,
    shortlist: int = 4,
    density: float = 3.0,
) -> IntArray:
    """The ``k`` pool candidates to grade next, by ensemble disagreement kept diverse.

    Parameters
    ----------
    pool_F : array_like, shape (n, l)
        Features of the candidates.
    ensemble : DisagreementModel
        E.g. an ensemble ``CostModel``; its ``predict_with_uncertainty`` std is used.
    k : int
        Number of queries.
    rng : numpy.random.Generator
        Breaks ties.
    pool_regions : array_like of int, shape (n,), optional
        Region of each candidate (needed with ``region``).
    region : int or sequence of int, optional
        Only candidates of these regions.
    exclude : sequence of int
        Pool indices not to pick (e.g. already graded).
    labelled_F : array_like, shape (m, l), optional
        Features already labelled: candidates near them count as less informative.
    shortlist : int
        Only the ``max(shortlist·k, 32)`` best candidates by ``std·ρ^β`` are considered.
    density : float
        β, the weight of representativeness (0: disagreement alone).  The default 3 was
        chosen on closed-loop + synthetic pools with simulated calibrators: at 100 graded
        responses β = 1 lost up to 0.05 in held-out Spearman ρ to random selection (the
        disagreement concentrates on outlying failed responses), β = 3 matched it.

    Returns
    -------
    ndarray of int, shape (≤ k,)
        Pool indices in the order picked (fewer than ``k`` if fewer are eligible).

    Examples
    --------
    >>> import numpy as np
    >>> class Spread:  # an "ensemble" that disagrees most where feature 0 is large
    ...     def predict_with_uncertainty(self, F):
    ...         return np.zeros(len(F)), np.abs(F[:, 0])
    >>> F = np.random.default_rng(0).normal(size=(100, 3))
    >>> picks = select_queries(F, Spread(), 3, np.random.default_rng(0))
    >>> bool(np.abs(F[picks, 0]).mean() > 2 * np.abs(F[:, 0]).mean())
    True
    >>> plain = select_queries(F, Spread(), 3, np.random.default_rng(0), density=0.0)
    >>> int(plain[0]) == int(np.argmax(np.abs(F[:, 0])))  # disagreement alone: the largest
    True
    """
    if k < 0 or shortlist < 1:
        raise InvalidInputError("k must be ≥ 0 and shortlist ≥ 1")
    F = _pool(pool_F)
    idx = eligible_indices(F.shape[0], pool_regions=pool_regions, region=region, exclude=exclude)
    if idx.size == 0 or k == 0:
        return np.zeros(0, dtype=np.int64)
    _, std = ensemble.predict_with_uncertainty(F[idx])
    std = np.asarray(std, dtype=np.float64).ravel()
    if std.shape != idx.shape or not np.all(np.isfinite(std)):
        raise InvalidInputError("the ensemble returned a malformed standard deviation")
    Z_all = robust_scale(F[idx], F)
    value = std * density_weight(Z_all) ** density if density > 0.0 else std
    top = np.argsort(-value, kind="stable")[: max(shortlist * k, _MIN_SHORTLIST)]
    labelled = _labelled(labelled_F, F.shape[1])
    chosen = _greedy_diverse(Z_all[top], value[top], robust_scale(labelled, F), k, rng)
    return np.asarray(idx[top[chosen]], dtype=np.int64)


def cold_start(
    pool_F: ArrayLike,
    k: int,
    rng: np.random.Generator,
    *,
    pool_regions: ArrayLike | None = None,
    region: int | Sequence[int] | None = None,
    exclude: Sequence[int] = (),
) -> IntArray:
    """``k`` representative, diverse candidates before any model exists.

    Parameters and return value as :func:`select_queries` (no ensemble).  The picks are the
    pool rows nearest to the centres of a k-means clustering (random seeds from ``rng``) in
    robustly scaled feature space, best-matched centres first, among the typical candidates
    (10th-neighbour distance within the pool's 90th percentile: isolated outliers are left
    to the model-based selection and to label synthesis).
    """
    if k < 0:
        raise InvalidInputError("k must be ≥ 0")
    F = _pool(pool_F)
    idx = eligible_indices(F.shape[0], pool_regions=pool_regions, region=region, exclude=exclude)
    if idx.size == 0 or k == 0:
        return np.zeros(0, dtype=np.int64)
    Z = robust_scale(F[idx], F)
    r = neighbour_distance(Z, 10)
    typical = np.flatnonzero(r <= np.percentile(r, _TYPICAL_PERCENTILE))
    if typical.size < k:  # too few typical ones: use them all and fill from the rest
        typical = np.argsort(r, kind="stable")[: min(k, idx.size)]
    chosen = typical[representatives(Z[typical], k, rng)]
    return np.asarray(idx[chosen], dtype=np.int64)


def mix_probes(
    new: Sequence[int], graded: Sequence[int], rng: np.random.Generator, *, rate: float = 0.1
) -> list[Query]:
    """Replace each slot of ``new`` with probability ``rate`` by a graded response (probe).

    Parameters
    ----------
    new : sequence of int
        Pool indices chosen for grading.
    graded : sequence of int
        Pool indices already graded (probe candidates); no probes when empty.
    rng : numpy.random.Generator
        Draws which slots become probes and which graded responses they repeat.
    rate : float
        Probability in [0, 1] that a slot is a probe.
    """
    if not 0.0 <= rate <= 1.0:
        raise InvalidInputError(f"probe rate must lie in [0, 1], got {rate}")
    pool = [int(g) for g in graded]
    order = list(rng.permutation(len(pool))) if pool else []
    out: list[Query] = []
    for i in new:
        if order and rng.random() < rate:
            out.append(Query(pool[order.pop()], probe=True))
        else:
            out.append(Query(int(i)))
    return out


def next_queries(
    pool_F: ArrayLike,
    k: int,
    rng: np.random.Generator,
    *,
    ensemble: DisagreementModel | None = None,
    graded: Sequence[int] = (),
    probe_rate: float = 0.1,
    pool_regions: ArrayLike | None = None,
    region: int | Sequence[int] | None = None,
) -> list[Query]:
    """The next ``k`` items for a calibrator: cold start or disagreement, plus probes.

    Graded pool items are never picked as new queries; they serve as probes and, with an
    ensemble, as the labelled set that diversity is measured against.
    """
    F = _pool(pool_F)
    if ensemble is None:
        new = cold_start(F, k, rng, pool_regions=pool_regions, region=region, exclude=graded)
    else:
        labelled = F[np.asarray(list(graded), dtype=np.int64)] if graded else None
        new = select_queries(
            F,
            ensemble,
            k,
            rng,
            pool_regions=pool_regions,
            region=region,
            exclude=graded,
            labelled_F=labelled,
        )
    if region is not None and graded:
        allowed = set(eligible_indices(F.shape[0], pool_regions=pool_regions, region=region))
        graded = [g for g in graded if g in allowed]
    return mix_probes(new.tolist(), graded, rng, rate=probe_rate)
