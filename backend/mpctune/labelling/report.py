"""What a cost model's report says: its predictions of the training grades, each grader's
count and self-consistency, and the agreement between graders (human labels only)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from mpctune.conventions import SPLIT_NAMES
from mpctune.errors import MpctuneError
from mpctune.store import CostModelRecord, Store

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Predictions:
    """Given and predicted grades (0–10) of the labels a model was trained on, with the
    split of each (``train``, ``dev``, ``test``; ``unknown`` for an unrecorded one)."""

    given: tuple[float, ...]
    predicted: tuple[float, ...]
    split: tuple[str, ...]


@dataclass(frozen=True)
class RaterStats:
    """One grader: how many human labels, and how consistently they re-graded repeats
    (None when they have no repeated probe yet)."""

    user_id: int
    name: str
    n_labels: int
    self_consistency: float | None


@dataclass(frozen=True)
class ModelReport:
    """Everything the models page shows about a cost model beyond its stored metadata."""

    predictions: Predictions
    raters: tuple[RaterStats, ...]
    agreement: dict[str, Any]
    """``raters``, ``items_graded_by_two_or_more``, ``krippendorff_alpha``, ``icc_2_1``,
    ``items_graded_by_all`` (statistics that cannot be computed are None)."""


@lru_cache(maxsize=16)
def _predictions(model_id: int, artifact: bytes) -> Predictions:
    """Given/predicted grades of the training labels, as the artifact records them."""
    # Imported here: the API process imports this package, and must start without torch.
    from mpctune.costmodel import CostModel

    try:
        record = CostModel.from_bytes(artifact).record
    except (MpctuneError, ValueError, KeyError) as exc:
        _log.warning("cost model %d: artifact unreadable: %s", model_id, exc)
        record = None
    if record is None:
        return Predictions((), (), ())
    return Predictions(
        given=tuple(float(v) for v in record.given),
        predicted=tuple(float(v) for v in record.predicted),
        split=tuple(
            SPLIT_NAMES[int(s)] if 0 <= int(s) < len(SPLIT_NAMES) else "unknown"
            for s in record.split
        ),
    )


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _raters_and_agreement(store: Store) -> tuple[tuple[RaterStats, ...], dict[str, Any]]:
    from mpctune.costmodel import LabelSet, agreement

    ts = store.labels.training_set(include_synthetic=False)
    if len(ts.grades) == 0:
        return (), {}
    names = store.users.names()
    labels = LabelSet(
        ts.features,
        ts.grades,
        raters=[str(r) for r in ts.rater_ids],
        kinds=list(ts.kinds),
        trajectory_ids=ts.trajectory_ids,
    )
    stats = agreement(labels)
    raters = tuple(
        RaterStats(
            user_id=int(r.rater),
            name=names.get(int(r.rater), r.rater),
            n_labels=r.n_labels,
            self_consistency=_finite(r.self_consistency),
        )
        for r in stats.per_rater
    )
    flat = {
        "raters": len(stats.raters),
        "items_graded_by_two_or_more": stats.n_items,
        "krippendorff_alpha": _finite(stats.krippendorff_alpha),
        "icc_2_1": _finite(stats.icc),
        "items_graded_by_all": stats.n_complete,
    }
    return raters, flat


def model_report(store: Store, record: CostModelRecord) -> ModelReport:
    """The report of one stored cost model (agreement over every human label stored now).

    Statistics that fail (e.g. too few graders) are left out and logged, not raised.
    """
    try:
        raters, stats = _raters_and_agreement(store)
    except (MpctuneError, ValueError) as exc:
        _log.warning("agreement statistics unavailable: %s", exc)
        raters, stats = (), {}
    return ModelReport(_predictions(record.id, record.artifact), raters, stats)
