"""Query selection (active learning): what a calibrator should grade next.

- :func:`select_queries` — with a cost-model ensemble: the candidates where the members
  disagree most (largest predictive standard deviation), kept diverse by a greedy
  max-min rule in standardised feature space.  Among the ``max(shortlist·k, 32)`` most
  uncertain candidates, each pick maximises ``std_i · (1 − exp(−d_i/d₀))``, where ``d_i`` is the
  distance to the nearest already chosen or already labelled response and ``d₀`` the median
  nearest-neighbour distance within the shortlist: the most uncertain candidate comes first,
  near-duplicates of chosen ones are pushed down.  (Rankings longer than 256 continue in
  the order of that score after the 256th pick.)
- :func:`cold_start` — before any model exists: farthest-point (k-centre) sampling in
  standardised feature space from a random first candidate, for coverage.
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

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_MIN_SHORTLIST = 32
_GREEDY_LIMIT = 256  # picks made one by one; longer rankings continue by score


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


def standardise(F: FloatArray, reference: FloatArray) -> FloatArray:
    """``(F − mean)/std`` with the column statistics of ``reference`` (std floored)."""
    mu = reference.mean(axis=0)
    sd = reference.std(axis=0)
    sd = np.where(sd > 1e-12, sd, 1.0)
    return np.asarray((F - mu) / sd)


def _nearest(Z: FloatArray, others: FloatArray, chunk: int = 1024) -> FloatArray:
    """Distance from each row of ``Z`` to its nearest row of ``others`` (chunked, 2-D only)."""
    if others.shape[0] == 0:
        return np.full(Z.shape[0], np.inf)
    sq_others = np.sum(others**2, axis=1)
    out = np.empty(Z.shape[0])
    for a in range(0, Z.shape[0], chunk):
        block = Z[a : a + chunk]
        sq = np.sum(block**2, axis=1)[:, None] + sq_others[None, :] - 2.0 * block @ others.T
        out[a : a + chunk] = np.sqrt(np.clip(sq.min(axis=1), 0.0, None))
    return out


def _typical_spacing(Z: FloatArray, rng: np.random.Generator, sample: int = 512) -> float:
    """Median nearest-neighbour distance among (a random subsample of) the rows of ``Z``."""
    if Z.shape[0] < 2:
        return 1.0
    S = Z[rng.choice(Z.shape[0], min(sample, Z.shape[0]), replace=False)]
    sq = np.sum(S**2, axis=1)
    d2 = sq[:, None] + sq[None, :] - 2.0 * S @ S.T
    np.fill_diagonal(d2, np.inf)
    d0 = float(np.median(np.sqrt(np.clip(d2.min(axis=1), 0.0, None))))
    return d0 if np.isfinite(d0) and d0 > 0.0 else 1.0


def _greedy_diverse(
    Z: FloatArray, std: FloatArray, labelled: FloatArray, k: int, rng: np.random.Generator
) -> list[int]:
    d = _nearest(Z, labelled)
    d0 = _typical_spacing(Z, rng)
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
        Only the ``max(shortlist·k, 32)`` most uncertain candidates are considered.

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
    >>> int(picks[0]) == int(np.argmax(np.abs(F[:, 0])))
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
    top = idx[np.argsort(-std, kind="stable")[: max(shortlist * k, _MIN_SHORTLIST)]]
    top_std = std[np.searchsorted(idx, top)]
    labelled = np.zeros((0, F.shape[1])) if labelled_F is None else _pool(labelled_F)
    Z = standardise(F[top], F)
    chosen = _greedy_diverse(Z, top_std, standardise(labelled, F), k, rng)
    return np.asarray(top[chosen], dtype=np.int64)


def cold_start(
    pool_F: ArrayLike,
    k: int,
    rng: np.random.Generator,
    *,
    pool_regions: ArrayLike | None = None,
    region: int | Sequence[int] | None = None,
    exclude: Sequence[int] = (),
) -> IntArray:
    """``k`` diverse candidates before any model exists (farthest-point sampling).

    Parameters and return value as :func:`select_queries` (no ensemble); the first pick is
    random, each next one is the eligible candidate farthest from all picked ones.
    """
    if k < 0:
        raise InvalidInputError("k must be ≥ 0")
    F = _pool(pool_F)
    idx = eligible_indices(F.shape[0], pool_regions=pool_regions, region=region, exclude=exclude)
    if idx.size == 0 or k == 0:
        return np.zeros(0, dtype=np.int64)
    Z = standardise(F[idx], F)
    chosen = [int(rng.integers(idx.size))]
    d = np.linalg.norm(Z - Z[chosen[0]], axis=1)
    while len(chosen) < min(k, idx.size):
        d[chosen] = -np.inf
        i = int(np.argmax(d))
        chosen.append(i)
        d = np.minimum(d, np.linalg.norm(Z - Z[i], axis=1))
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
