"""Geometry of feature space for query selection: robust scaling, distances, density.

Response features are heavy-tailed (a failed response has a settling time of 7 s and
overshoots of 100 % and more), so plain z-scores let a few outliers dominate every
distance.  :func:`robust_scale` centres on the median, scales by the interquartile range
(or the standard deviation where the IQR is zero, as for features that are mostly 0) and
compresses the tails with ``sign(z)·log(1 + |z|)``.  All distances below are Euclidean in
that space; they are computed in chunks, never as an (n, m, l) array.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
_CHUNK = 1024


def robust_scale(F: FloatArray, reference: FloatArray) -> FloatArray:
    """Robustly scaled, tail-compressed features (statistics from ``reference``), (n, l)."""
    med = np.median(reference, axis=0)
    q75, q25 = np.percentile(reference, [75, 25], axis=0)
    scale = (q75 - q25) / 1.349
    sd = reference.std(axis=0)
    scale = np.where(scale > 1e-12, scale, np.where(sd > 1e-12, sd, 1.0))
    z = (F - med) / scale
    return np.asarray(np.sign(z) * np.log1p(np.abs(z)))


def _squared_distances(A: FloatArray, B: FloatArray) -> FloatArray:
    sq = np.sum(A**2, axis=1)[:, None] + np.sum(B**2, axis=1)[None, :] - 2.0 * A @ B.T
    return np.asarray(np.clip(sq, 0.0, None))


def nearest_distance(Z: FloatArray, others: FloatArray) -> FloatArray:
    """Distance from each row of ``Z`` to its nearest row of ``others`` (inf if none), (n,)."""
    if others.shape[0] == 0:
        return np.full(Z.shape[0], np.inf)
    out = np.empty(Z.shape[0])
    for a in range(0, Z.shape[0], _CHUNK):
        out[a : a + _CHUNK] = np.sqrt(_squared_distances(Z[a : a + _CHUNK], others).min(axis=1))
    return out


def neighbour_distance(Z: FloatArray, k: int) -> FloatArray:
    """Distance from each row of ``Z`` to its ``k``-th nearest other row, (n,).

    Small in dense parts of the pool, large for isolated (outlying) candidates.
    """
    n = Z.shape[0]
    if n < 2:
        return np.ones(n)
    k = min(k, n - 1)
    out = np.empty(n)
    for a in range(0, n, _CHUNK):
        d2 = _squared_distances(Z[a : a + _CHUNK], Z)
        out[a : a + _CHUNK] = np.sqrt(np.partition(d2, k, axis=1)[:, k])  # k-th after self
    return out


def density_weight(Z: FloatArray, k: int = 10) -> FloatArray:
    """Representativeness ``1/(1 + r_i/median(r))`` with ``r`` the k-th neighbour distance."""
    r = neighbour_distance(Z, k)
    med = float(np.median(r))
    return np.asarray(1.0 / (1.0 + r / (med if med > 0.0 else 1.0)))


def typical_spacing(Z: FloatArray, rng: np.random.Generator, sample: int = 512) -> float:
    """Median nearest-neighbour distance among (a random subsample of) the rows of ``Z``."""
    if Z.shape[0] < 2:
        return 1.0
    S = Z[rng.choice(Z.shape[0], min(sample, Z.shape[0]), replace=False)]
    d2 = _squared_distances(S, S)
    np.fill_diagonal(d2, np.inf)
    d0 = float(np.median(np.sqrt(d2.min(axis=1))))
    return d0 if np.isfinite(d0) and d0 > 0.0 else 1.0


def representatives(Z: FloatArray, k: int, rng: np.random.Generator, iters: int = 25) -> IntArray:
    """``k`` distinct rows of ``Z`` that represent it: the rows nearest to k-means centres.

    Seeded with ``k`` random rows (not k-means++, whose distance-weighted seeding starts
    clusters on outliers), then at most ``iters`` Lloyd iterations: clusters follow the
    density, so dense regions get several representatives and isolated outliers rarely one.
    """
    n = Z.shape[0]
    k = min(k, n)
    centres = Z[rng.choice(n, k, replace=False)]
    for _ in range(iters):
        label = np.argmin(_squared_distances(Z, centres), axis=1)
        moved = np.array(
            [Z[label == c].mean(axis=0) if np.any(label == c) else centres[c] for c in range(k)]
        )
        if np.allclose(moved, centres):
            break
        centres = moved
    d2 = _squared_distances(centres, Z)
    chosen: list[int] = []
    for c in np.argsort(d2.min(axis=1)):  # best-matched centres claim their row first
        for i in np.argsort(d2[c]):
            if int(i) not in chosen:
                chosen.append(int(i))
                break
    return np.asarray(chosen, dtype=np.int64)
