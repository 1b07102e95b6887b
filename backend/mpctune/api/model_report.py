"""Cost-model detail: predicted vs given grades from the stored artifact, raters, agreement."""

from __future__ import annotations

import logging
import math
from functools import lru_cache
from typing import Any

from mpctune.api import schemas
from mpctune.api.serializers import cost_model_summary
from mpctune.errors import MpctuneError
from mpctune.store import CostModelRecord, Store

_log = logging.getLogger(__name__)
_SPLITS = ("train", "dev", "test")


@lru_cache(maxsize=16)
def _predictions(model_id: int, artifact: bytes) -> schemas.Predictions:
    """Given/predicted grades of the training labels, as the artifact records them."""
    from mpctune.costmodel import CostModel

    try:
        record = CostModel.from_bytes(artifact).record
    except (MpctuneError, ValueError, KeyError) as exc:
        _log.warning("cost model %d: artifact unreadable: %s", model_id, exc)
        record = None
    if record is None:
        return schemas.Predictions(given=[], predicted=[], split=[])
    return schemas.Predictions(
        given=[float(v) for v in record.given],
        predicted=[float(v) for v in record.predicted],
        split=[_SPLITS[int(s)] if 0 <= int(s) < 3 else "unknown" for s in record.split],
    )


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _raters_and_agreement(store: Store) -> tuple[list[schemas.Rater], dict[str, Any]]:
    """Per-calibrator counts and self-consistency, and inter-rater agreement (human labels)."""
    from mpctune.costmodel import LabelSet, agreement

    ts = store.labels.training_set(include_synthetic=False)
    if len(ts.grades) == 0:
        return [], {}
    names = store.users.names()
    labels = LabelSet(
        ts.features,
        ts.grades,
        raters=[str(r) for r in ts.rater_ids],
        kinds=list(ts.kinds),
        trajectory_ids=ts.trajectory_ids,
    )
    stats = agreement(labels)
    raters = [
        schemas.Rater(
            user_id=int(r.rater),
            name=names.get(int(r.rater), r.rater),
            n_labels=r.n_labels,
            self_consistency=_clean(r.self_consistency),
        )
        for r in stats.per_rater
    ]
    flat = {
        "raters": len(stats.raters),
        "items_graded_by_two_or_more": stats.n_items,
        "krippendorff_alpha": _clean(stats.krippendorff_alpha),
        "icc_2_1": _clean(stats.icc),
        "items_graded_by_all": stats.n_complete,
    }
    return raters, flat


def cost_model_detail(store: Store, record: CostModelRecord) -> schemas.CostModelDetail:
    """Everything the models page shows about one cost model."""
    try:
        raters, agreement = _raters_and_agreement(store)
    except (MpctuneError, ValueError) as exc:
        _log.warning("agreement statistics unavailable: %s", exc)
        raters, agreement = [], {}
    summary = cost_model_summary(record)
    return schemas.CostModelDetail(
        **summary.model_dump(),
        provenance=record.provenance,
        predictions=_predictions(record.id, record.artifact),
        raters=raters,
        agreement=agreement,
    )
