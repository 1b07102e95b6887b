"""Query selection: disagreement first, diverse, region-restricted, cold start, probes."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.errors import InvalidInputError
from mpctune.expert import Query, cold_start, mix_probes, next_queries, select_queries


class KnownSpread:
    """A fake ensemble whose disagreement is a known function of the features."""

    def __init__(self, column: int = 0) -> None:
        self.column = column

    def predict_with_uncertainty(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.full(F.shape[0], 5.0), np.abs(F[:, self.column])


def pool(n: int = 400, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 5))


def test_high_disagreement_candidates_are_preferred() -> None:
    P = pool()
    picks = select_queries(P, KnownSpread(), 10, np.random.default_rng(0))
    std = np.abs(P[:, 0])
    assert picks.size == 10 and len(set(picks.tolist())) == 10
    assert std[picks[0]] >= np.percentile(std, 90)
    # from the most uncertain part of the pool, mean spread well above the pool's
    assert set(picks.tolist()) <= set(np.argsort(-std)[:80].tolist())
    assert std[picks].mean() > 2.5 * std.mean()
    # without the representativeness weight, the most uncertain comes first
    plain = select_queries(P, KnownSpread(), 10, np.random.default_rng(0), density=0.0)
    assert plain[0] == int(np.argmax(std))
    assert set(plain.tolist()) <= set(np.argsort(-std)[:40].tolist())


def test_near_duplicates_are_not_picked_together() -> None:
    P = pool(200)
    dup = np.repeat(P[:1] * 0 + np.array([[4.0, 0, 0, 0, 0]]), 6, axis=0)
    dup += 1e-6 * np.random.default_rng(1).normal(size=dup.shape)
    P2 = np.vstack([dup, P])  # six near-identical top-uncertainty candidates
    picks = select_queries(P2, KnownSpread(), 5, np.random.default_rng(0))
    assert np.sum(picks < 6) == 1
    # ... and a candidate next to an already labelled response loses to a farther one.
    picks_l = select_queries(P2, KnownSpread(), 1, np.random.default_rng(0), labelled_F=dup[:1])
    assert picks_l[0] >= 6


def test_region_restriction_and_exclusion() -> None:
    P = pool()
    regions = np.arange(P.shape[0]) % 12
    picks = select_queries(
        P, KnownSpread(), 8, np.random.default_rng(0), pool_regions=regions, region=3
    )
    assert np.all(regions[picks] == 3)
    top = int(np.argmax(np.abs(P[:, 0])))
    picks = select_queries(P, KnownSpread(), 8, np.random.default_rng(0), exclude=[top])
    assert top not in picks
    with pytest.raises(InvalidInputError):
        select_queries(P, KnownSpread(), 3, np.random.default_rng(0), region=2)
    with pytest.raises(InvalidInputError, match="columns"):
        select_queries(P, KnownSpread(), 3, np.random.default_rng(0), labelled_F=P[:4, :2])
    none_labelled = select_queries(P, KnownSpread(), 3, np.random.default_rng(0), labelled_F=P[:0])
    assert (
        none_labelled.tolist()
        == select_queries(P, KnownSpread(), 3, np.random.default_rng(0)).tolist()
    )


def test_cold_start_covers_the_pool() -> None:
    P = pool(500)
    k = 12

    def coverage(idx: np.ndarray) -> float:  # mean distance of the pool to its nearest pick
        d = np.linalg.norm(P[:, None] - P[idx][None], axis=-1)
        return float(d.min(axis=1).mean())

    def min_pairwise(idx: np.ndarray) -> float:
        d = np.linalg.norm(P[idx][:, None] - P[idx][None], axis=-1)
        return float(d[np.triu_indices(len(idx), 1)].min())

    picks = cold_start(P, k, np.random.default_rng(0))
    assert len(set(picks.tolist())) == k
    rng = np.random.default_rng(1)
    randoms = [rng.choice(500, k, replace=False) for _ in range(50)]
    assert coverage(picks) < np.percentile([coverage(r) for r in randoms], 10)
    assert min_pairwise(picks) > np.median([min_pairwise(r) for r in randoms])
    assert cold_start(P, 600, np.random.default_rng(0)).size == 500


def test_cold_start_prefers_typical_over_outlying_candidates() -> None:
    P = pool(300)
    P[:10] *= 25.0  # ten far outliers
    picks = cold_start(P, 15, np.random.default_rng(0))
    assert np.sum(picks < 10) <= 2  # farthest-point sampling would take all ten first


def test_probes_come_at_the_configured_rate() -> None:
    rng = np.random.default_rng(0)
    graded = list(range(1000, 1400))
    queries = [q for _ in range(200) for q in mix_probes(range(10), graded, rng, rate=0.2)]
    rate = np.mean([q.probe for q in queries])
    assert abs(rate - 0.2) < 0.03
    assert all(q.index in graded for q in queries if q.probe)
    assert all(q.index < 10 for q in queries if not q.probe)
    assert mix_probes([1, 2], [], rng, rate=1.0) == [Query(1), Query(2)]
    batch = mix_probes(range(50), [7, 8], rng, rate=1.0)
    assert sorted(q.index for q in batch if q.probe) == [7, 8]  # no repeats within a batch
    with pytest.raises(InvalidInputError):
        mix_probes([1], [2], rng, rate=1.5)


def test_next_queries_switches_from_cold_start_to_disagreement() -> None:
    P = pool(300)
    graded = [0, 1, 2, 3]
    cold = next_queries(P, 6, np.random.default_rng(0), graded=graded, probe_rate=0.0)
    warm = next_queries(
        P, 6, np.random.default_rng(0), ensemble=KnownSpread(), graded=graded, probe_rate=0.0
    )
    assert all(q.index not in graded for q in cold + warm)
    std = np.abs(P[:, 0])
    assert np.mean(std[[q.index for q in warm]]) > np.mean(std[[q.index for q in cold]])
    regions = np.arange(300) % 4
    probes = next_queries(
        P,
        20,
        np.random.default_rng(0),
        graded=graded,
        probe_rate=1.0,
        pool_regions=regions,
        region=1,
    )
    # the only graded item of region 1 is the only probe, shown once; the rest are new
    assert [q.index for q in probes if q.probe] == [1]
    assert all(regions[q.index] == 1 and q.index not in graded for q in probes if not q.probe)


def test_ranking_the_whole_pool_is_a_permutation() -> None:
    P = pool(1500)
    order = select_queries(P, KnownSpread(), P.shape[0], np.random.default_rng(0), shortlist=1000)
    assert sorted(order.tolist()) == list(range(P.shape[0]))
    std = np.abs(P[:, 0])
    assert std[order[:100]].mean() > std[order[-100:]].mean() + 1.0
