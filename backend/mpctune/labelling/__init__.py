"""Labelling service: what a calibrator grades next, the active-learning ranking behind
it, and what a cost model's report says about the grades and the graders.

Between :mod:`mpctune.store` (rows) and its callers (:mod:`mpctune.jobs`, :mod:`mpctune.api`):
the store runs the queries, this package decides (probe cadence, ranked or cold-start order,
leases, the minimum number of labels a model needs) and calls the numerical packages
(:mod:`mpctune.costmodel`, :mod:`mpctune.expert`). Routers and workers call these functions,
never the store's labelling queries.

- :mod:`mpctune.labelling.queue` — :func:`next_item`, :func:`next_pair`, :func:`progress`;
- :mod:`mpctune.labelling.grades` — :func:`grade`, :func:`undo`, :func:`skip`,
  :func:`compare`, :func:`visible_labels`, :func:`trajectory`, :func:`settling`, :func:`measured`;
- :mod:`mpctune.labelling.ranking` — :func:`ensure_ranking` (the cost model on the pool);
- :mod:`mpctune.labelling.report` — :func:`model_report` (predictions, raters, agreement).
"""

from mpctune.labelling.grades import (
    compare,
    grade,
    measured,
    settling,
    skip,
    trajectory,
    undo,
    visible_labels,
)
from mpctune.labelling.queue import (
    LEASE_SECONDS,
    MIN_LABELS,
    PROBE_EVERY,
    LabellingProgress,
    NextItem,
    next_item,
    next_pair,
    progress,
)
from mpctune.labelling.ranking import ACTIVE_SHORTLIST, ensure_ranking
from mpctune.labelling.report import ModelReport, Predictions, RaterStats, model_report

__all__ = [
    "ACTIVE_SHORTLIST",
    "LEASE_SECONDS",
    "MIN_LABELS",
    "PROBE_EVERY",
    "LabellingProgress",
    "ModelReport",
    "NextItem",
    "Predictions",
    "RaterStats",
    "compare",
    "ensure_ranking",
    "grade",
    "measured",
    "model_report",
    "next_item",
    "next_pair",
    "progress",
    "settling",
    "skip",
    "trajectory",
    "undo",
    "visible_labels",
]
