"""The active-learning ranking: the pool ordered by how much a grade of each response would
teach the latest cost model.

The first :data:`ACTIVE_SHORTLIST` come from :func:`mpctune.expert.select_queries` with the
model's ensemble (disagreement kept diverse), the rest by the ensemble's disagreement, most
uncertain first. Computed at most once per (cost model, pool) and stored, so serving it is
one indexed query; the worker computes it after every train and generate task.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from mpctune.errors import MpctuneError
from mpctune.store import Store
from mpctune.store import labelling as queries
from mpctune.store.records import FloatArray

_log = logging.getLogger(__name__)

ACTIVE_SHORTLIST = 200


def _rank_pool(model_bytes: bytes, features: FloatArray, seed: int) -> np.ndarray[Any, Any]:
    """Order of the pool rows (most informative first) under the cost model's ensemble;
    ties in disagreement broken at random (``seed``)."""
    # Imported here: the API process imports this package, and must start without torch.
    from mpctune.costmodel import CostModel
    from mpctune.expert import select_queries

    model = CostModel.from_bytes(model_bytes)
    rng = np.random.default_rng(seed)
    spread = model.predict_with_uncertainty(features).std
    by_spread = np.lexsort((rng.random(len(features)), -spread))
    k = min(len(features), ACTIVE_SHORTLIST)
    chosen = np.asarray(select_queries(features, model, k, rng), dtype=np.int64)
    rest = by_spread[~np.isin(by_spread, chosen)]
    return np.concatenate([chosen, rest])


def _n_features(artifact: bytes) -> int:
    from mpctune.costmodel import CostModel

    try:
        return CostModel.from_bytes(artifact).n_features
    except (MpctuneError, ValueError, KeyError) as exc:
        _log.warning("cost model artifact unusable for active learning: %s", exc)
        return 0


def _safe_rank(artifact: bytes, features: FloatArray | None, seed: int) -> list[int]:
    if features is None or len(features) == 0:
        return []
    try:
        return [int(i) for i in _rank_pool(artifact, features, seed)]
    except (MpctuneError, ValueError, TypeError) as exc:
        _log.warning("active-learning ranking failed, cold-start order kept: %s", exc)
        return []


def _due(state: tuple[int | None, int | None, int | None]) -> bool:
    ranking_id, model_id, max_tid = state
    return ranking_id is None and model_id is not None and max_tid is not None


def ensure_ranking(store: Store, *, wait: bool = True) -> int | None:
    """Id of the active-learning ranking for the latest cost model and pool, computing it if
    it is missing (None: no model or pool, or ``wait`` is False and this process is ranking
    already).

    Computed at most once per (cost model, pool) across threads and processes; a model that
    cannot be loaded or score the pool leaves cold-start order in force (logged). Seconds of
    work: call it from a worker or a background task, not while a request waits.
    """
    state = queries.ranking_state(store)
    if not _due(state):
        return state[0]
    lock = store.database.lock
    if not lock.acquire(blocking=wait):
        return None
    try:
        state = queries.ranking_state(store)
        ranking_id, model_id, max_tid = state
        if not _due(state) or model_id is None or max_tid is None:
            return ranking_id
        model = store.cost_models.get(model_id)
        n_features = _n_features(model.artifact)
        ids: list[int] = []
        features: FloatArray | None = None
        if n_features:
            ids, features = queries.pool_features(
                store, feature_set=model.feature_set, n_features=n_features
            )
        order = _safe_rank(model.artifact, features, model_id)
        return queries.store_ranking(
            store,
            model_id=model_id,
            max_trajectory_id=max_tid,
            ordered_ids=[ids[i] for i in order],
        )
    finally:
        lock.release()
