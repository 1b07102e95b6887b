"""Fit statistics of a cost model on one split: RMSE, MAE and Spearman rank correlation.

Beside the overall ρ, :func:`top_spearman` measures the model's *resolution among good
responses*: ρ restricted to the best quartile by given grade.  A tuner needs exactly that
(which of two good responses is better); an overall ρ of 0.95 can hide a model that is flat
at the top.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from mpctune.conventions import GRADE_MAX, GRADE_MIN


@dataclass(frozen=True)
class SplitMetrics:
    """How well predicted grades match the given ones on one split.

    Attributes
    ----------
    n : int
        Number of labels in the split.
    rmse, mae : float
        Root-mean-square and mean absolute error [grade points] of the predictions clipped
        to the grade scale; NaN when ``n == 0``.
    spearman : float
        Spearman rank correlation of predicted and given grades; NaN when fewer than three
        labels or either side is constant.
    pair_accuracy : float
        Share of the split's comparisons whose preferred response has the higher predicted
        grade (ties count half); NaN without comparisons.
    n_pairs : int
        Number of comparisons in the split.
    spearman_top : float
        Spearman ρ among the best quartile of the split by given grade (:func:`top_spearman`);
        NaN with fewer than three labels there.
    n_top : int
        Labels in that quartile.
    """

    n: int
    rmse: float
    mae: float
    spearman: float
    pair_accuracy: float = math.nan
    n_pairs: int = 0
    spearman_top: float = math.nan
    n_top: int = 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; NaN becomes None."""
        return {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in vars(self).items()
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SplitMetrics:
        """Inverse of :meth:`to_dict`."""

        def num(key: str) -> float:
            value = data.get(key)
            return math.nan if value is None else float(value)

        return cls(
            n=int(data["n"]),
            rmse=num("rmse"),
            mae=num("mae"),
            spearman=num("spearman"),
            pair_accuracy=num("pair_accuracy"),
            n_pairs=int(data.get("n_pairs", 0)),
            spearman_top=num("spearman_top"),
            n_top=int(data.get("n_top", 0)),
        )


def spearman(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Spearman's ρ of two equally long vectors; NaN when undefined (n < 3 or constant)."""
    if a.size < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return math.nan
    return float(stats.spearmanr(a, b).statistic)


def top_spearman(
    predicted: NDArray[np.float64], given: NDArray[np.float64], *, fraction: float = 0.25
) -> tuple[float, int]:
    """Spearman's ρ among the responses whose given grade is in the top ``fraction``.

    Parameters
    ----------
    predicted, given : ndarray, shape (n,)
        Predicted and given (or true) grades [grade points, higher is better].
    fraction : float
        Share of the best responses kept (0.25: the best quartile); ties at the cut-off are
        kept.

    Returns
    -------
    rho : float
        NaN when fewer than three responses are kept or either side is constant.
    n_top : int
        Responses kept.

    Examples
    --------
    >>> import numpy as np
    >>> g = np.arange(40.0)
    >>> top_spearman(g, g)
    (1.0, 10)
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must lie in (0, 1], got {fraction}")
    if given.size == 0:
        return math.nan, 0
    cut = np.quantile(given, 1.0 - fraction)
    top = given >= cut
    return spearman(predicted[top], given[top]), int(top.sum())


def pair_accuracy(
    predicted_a: NDArray[np.float64],
    predicted_b: NDArray[np.float64],
    target: NDArray[np.float64],
) -> float:
    """Agreement of predicted grade order with preference targets (1 a, 0 b, 0.5 tie)."""
    if target.size == 0:
        return math.nan
    predicted = np.where(
        predicted_a > predicted_b, 1.0, np.where(predicted_a < predicted_b, 0.0, 0.5)
    )
    return float(np.mean(1.0 - np.abs(predicted - target)))


def split_metrics(
    predicted: NDArray[np.float64],
    given: NDArray[np.float64],
    *,
    pairs: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> SplitMetrics:
    """Metrics of predicted vs given grades (both shape (n,)) and optional pair predictions.

    RMSE and MAE compare predictions clipped to the grade scale [0, 10] (a prediction of −1
    for a response graded 0 is no error); Spearman's ρ uses the unclipped predictions.
    """
    n = int(given.size)
    err = np.clip(predicted, GRADE_MIN, GRADE_MAX) - given
    pa, n_pairs = (math.nan, 0) if pairs is None else (pair_accuracy(*pairs), int(pairs[2].size))
    if n == 0:
        return SplitMetrics(0, math.nan, math.nan, math.nan, pa, n_pairs)
    rho_top, n_top = top_spearman(predicted, given)
    return SplitMetrics(
        n=n,
        rmse=float(np.sqrt(np.mean(err**2))),
        mae=float(np.mean(np.abs(err))),
        spearman=spearman(predicted, given),
        pair_accuracy=pa,
        n_pairs=n_pairs,
        spearman_top=rho_top,
        n_top=n_top,
    )
