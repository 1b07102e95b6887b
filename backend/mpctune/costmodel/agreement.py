"""Agreement between calibrators and each calibrator's consistency with themselves.

Between raters: Krippendorff's α for interval data (tolerates items not graded by everyone)
and ICC(2,1) — two-way random effects, absolute agreement, single rater (Shrout & Fleiss
1979) — on the items graded by every rater.  Within a rater: items graded more than once
(repeated probes) give the RMS difference between repeats and α over the repeat occasions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import krippendorff
import numpy as np
from numpy.typing import NDArray

from mpctune.costmodel.labels import LabelSet
from mpctune.errors import InvalidInputError


@dataclass(frozen=True)
class RaterConsistency:
    """One rater's labels and how well their repeated grades agree.

    Attributes
    ----------
    rater : str
        Rater id.
    n_labels : int
        Human grades given.
    n_repeated : int
        Responses this rater graded more than once.
    repeat_rmse : float
        RMS deviation of repeated grades from that response's mean grade [grade points],
        NaN without repeats.
    self_consistency : float
        Krippendorff's α (interval) over the rater's repeat occasions: 1 perfectly
        repeatable, 0 no better than chance; NaN without repeats.
    """

    rater: str
    n_labels: int
    n_repeated: int
    repeat_rmse: float
    self_consistency: float


@dataclass(frozen=True)
class Agreement:
    """Inter-rater agreement and per-rater self-consistency.

    Attributes
    ----------
    raters : tuple of str
        Raters compared (with at least one human label).
    n_items : int
        Responses graded by at least two raters.
    krippendorff_alpha : float
        Interval α over all responses graded by ≥ 2 raters (each rater's mean per response);
        NaN if none.
    icc : float
        ICC(2,1) on the responses graded by every rater; NaN if fewer than two such
        responses or fewer than two raters.
    n_complete : int
        Responses graded by every rater.
    per_rater : tuple of RaterConsistency
    """

    raters: tuple[str, ...]
    n_items: int
    krippendorff_alpha: float
    icc: float
    n_complete: int
    per_rater: tuple[RaterConsistency, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; NaN becomes None."""

        def clean(v: float) -> float | None:
            return None if math.isnan(v) else v

        return {
            "raters": list(self.raters),
            "n_items": self.n_items,
            "krippendorff_alpha": clean(self.krippendorff_alpha),
            "icc": clean(self.icc),
            "n_complete": self.n_complete,
            "per_rater": [
                {
                    "rater": r.rater,
                    "n_labels": r.n_labels,
                    "n_repeated": r.n_repeated,
                    "repeat_rmse": clean(r.repeat_rmse),
                    "self_consistency": clean(r.self_consistency),
                }
                for r in self.per_rater
            ],
        }


def icc_2_1(ratings: NDArray[np.float64]) -> float:
    """ICC(2,1) of a complete (items × raters) matrix; NaN if undefined.

    Examples
    --------
    >>> round(icc_2_1(np.array([[1.0, 1.0], [5.0, 5.0], [9.0, 9.0]])), 6)
    1.0
    """
    n, k = ratings.shape
    if n < 2 or k < 2:
        return math.nan
    grand = ratings.mean()
    ss_rows = k * np.sum((ratings.mean(axis=1) - grand) ** 2)
    ss_cols = n * np.sum((ratings.mean(axis=0) - grand) ** 2)
    ss_err = np.sum((ratings - grand) ** 2) - ss_rows - ss_cols
    ms_r, ms_c = ss_rows / (n - 1), ss_cols / (k - 1)
    ms_e = ss_err / ((n - 1) * (k - 1))
    denom = ms_r + (k - 1) * ms_e + k * (ms_c - ms_e) / n
    return math.nan if denom <= 0 else float((ms_r - ms_e) / denom)


def _alpha(reliability: NDArray[np.float64]) -> float:
    """Interval α of a (coders × items) matrix with NaN for missing; NaN if undefined."""
    pairable = np.sum(np.isfinite(reliability), axis=0) >= 2
    data = reliability[:, pairable]
    if data.shape[1] < 1 or np.unique(data[np.isfinite(data)]).size < 2:
        return math.nan
    return float(krippendorff.alpha(reliability_data=data, level_of_measurement="interval"))


def _rater_matrix(
    items: NDArray[np.int64],
    raters: NDArray[np.str_],
    grades: NDArray[np.float64],
    names: tuple[str, ...],
) -> NDArray[np.float64]:
    """(raters × items) mean grade per rater and item, NaN where not graded."""
    uniq = np.unique(items)
    col = np.searchsorted(uniq, items)
    total = np.zeros((len(names), uniq.size))
    count = np.zeros_like(total)
    row = np.searchsorted(np.asarray(names), raters)
    np.add.at(total, (row, col), grades)
    np.add.at(count, (row, col), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / count, np.nan)


def _self_consistency(
    rater: str, items: NDArray[np.int64], grades: NDArray[np.float64]
) -> RaterConsistency:
    uniq, inverse, counts = np.unique(items, return_inverse=True, return_counts=True)
    repeated = np.flatnonzero(counts >= 2)
    if repeated.size == 0:
        return RaterConsistency(rater, int(items.size), 0, math.nan, math.nan)
    occasions = np.full((int(counts.max()), uniq.size), np.nan)
    seen = np.zeros(uniq.size, dtype=np.int64)
    for item, g in zip(inverse.tolist(), grades.tolist(), strict=True):
        occasions[seen[item], item] = g
        seen[item] += 1
    sub = occasions[:, repeated]
    dev = sub - np.nanmean(sub, axis=0)
    rmse = float(np.sqrt(np.nanmean(dev**2)))
    return RaterConsistency(rater, int(items.size), int(repeated.size), rmse, _alpha(occasions))


def agreement(labels: LabelSet) -> Agreement:
    """Agreement statistics of the human grades in ``labels``.

    Items are responses, identified by ``labels.trajectory_ids`` (labels without an id are
    ignored).  A rater's repeated grades of one response are averaged for the between-rater
    statistics and compared with each other for their self-consistency.

    Raises
    ------
    InvalidInputError
        No human label carries a trajectory id.
    """
    keep = (labels.kinds == "human") & (labels.trajectory_ids >= 0)
    if not keep.any():
        raise InvalidInputError("agreement needs human labels with trajectory ids")
    items, raters, grades = labels.trajectory_ids[keep], labels.raters[keep], labels.grades[keep]
    names = tuple(str(r) for r in np.unique(raters))
    matrix = _rater_matrix(items, raters, grades, names)
    graded_by = np.sum(np.isfinite(matrix), axis=0)
    complete = matrix[:, graded_by == len(names)]
    per_rater = tuple(
        _self_consistency(name, items[raters == name], grades[raters == name]) for name in names
    )
    return Agreement(
        raters=names,
        n_items=int(np.sum(graded_by >= 2)),
        krippendorff_alpha=_alpha(matrix) if len(names) >= 2 else math.nan,
        icc=icc_2_1(complete.T) if len(names) >= 2 else math.nan,
        n_complete=int(complete.shape[1]) if len(names) >= 2 else 0,
        per_rater=per_rater,
    )
