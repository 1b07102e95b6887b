"""What the calibrators said about a region's shown responses, combined with the model.

The cost model is one function of the features for every region, fitted to every answer, and
a round's tuner goes where the model is most optimistic — so at the tuned response the model
tends to over-predict (the optimiser's curse), and a shown response the calibrator graded or
compared says more about itself than the model does.  :func:`region_posterior` combines both
per region: each shown response ``i`` has an unknown consensus grade ``x_i`` with the
model's prediction as prior,

.. math::

    x_i \\sim \\mathcal N(\\mu_i, \\sigma_i^2 + \\tau^2),

(``σ_i`` the ensemble spread, ``τ`` the model's error beyond it, :attr:`EvidenceConfig.
model_error`), and the answers as observations:

- a grade ``y`` of rater ``r`` (bias ``a_r``, scale ``b_r``, noise ``σ_r`` from the model's
  rater effects, :mod:`mpctune.costmodel.raters`):  ``(y − a_r)/b_r ~ N(x_i, (σ_r/b_r)²)``;
- a decided comparison, ``i`` preferred to ``j``:  probability ``Φ((x_i − x_j)/σ_c)``;
- a tie:  ``x_i − x_j ~ N(0, w²)`` (the two looked alike).

The log-posterior is concave; its maximum is found by Newton's method, and the spread comes
from its curvature there (Laplace).  Responses nobody answered about keep their prior.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import special

from mpctune.campaign.ledger import Ledger
from mpctune.costmodel import CostModel
from mpctune.errors import InvalidInputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EvidenceConfig:
    """Noise levels of :func:`region_posterior` [grade points].

    Attributes
    ----------
    model_error : float
        ``τ``: the model's error on one response beyond its ensemble spread.  On the campaign
        benchmark the rounds' models over-predicted the responses they proposed by 0.3–2.6
        grade points on average (rounds 2–4), far beyond their spread; the delivered results
        changed little for τ between 0 and 0.6.
    grade_noise : float
        ``σ_r`` of a rater the model has no effects for.
    comparison_noise : float
        ``σ_c`` of a decided comparison.
    tie_width : float
        ``w``: how far apart two responses called a tie may be.
    """

    model_error: float = 0.4
    grade_noise: float = 0.4
    comparison_noise: float = 0.3
    tie_width: float = 0.25

    def __post_init__(self) -> None:
        if (
            self.model_error < 0
            or min(self.grade_noise, self.comparison_noise, self.tie_width) <= 0
        ):
            raise InvalidInputError("evidence noise levels must be > 0 (model_error ≥ 0)")


def _rater_effects(model: CostModel) -> dict[str, dict[str, Any]]:
    effects = model.provenance.get("rater_effects") or {}
    raters: dict[str, dict[str, Any]] = effects.get("raters") or {}
    return raters


def _couple(matrix: FloatArray, i: int, j: int, w: float) -> None:
    """Add ``w·(x_i − x_j)²``'s curvature to ``matrix`` in place."""
    matrix[i, i] += w
    matrix[j, j] += w
    matrix[i, j] -= w
    matrix[j, i] -= w


def _spread(hessian: FloatArray) -> FloatArray:
    """Laplace spread: square roots of the diagonal of the inverse curvature."""
    return np.asarray(np.sqrt(np.diag(np.linalg.inv(hessian))), dtype=np.float64)


def region_posterior(
    keys: Sequence[int], ledger: Ledger, model: CostModel, config: EvidenceConfig | None = None
) -> tuple[FloatArray, FloatArray]:
    """Posterior mean and spread of the consensus grade of shown responses ``keys``.

    Parameters
    ----------
    keys : sequence of int
        Ledger keys (usually one region's shown responses); answers involving a response
        outside ``keys`` are left out.
    ledger : Ledger
    model : CostModel
        Gives the prior (ensemble mean and spread) and the rater effects, if it has them.
    config : EvidenceConfig, optional

    Returns
    -------
    mean, std : ndarray, shape (len(keys),)
    """
    config = config or EvidenceConfig()
    n = len(keys)
    if n == 0:
        return np.zeros(0), np.zeros(0)
    pos = {int(k): i for i, k in enumerate(keys)}
    F = np.vstack([ledger.responses[int(k)].features for k in keys])
    mu, sd = model.predict_with_uncertainty(F)
    # Linear-Gaussian part: prior plus grades, as a precision matrix and a linear term.
    precision = np.diag(1.0 / (sd**2 + config.model_error**2 + 1e-12))
    linear = precision @ mu
    effects = _rater_effects(model)
    for g in ledger.grades:
        i = pos.get(g.key)
        if i is None:
            continue
        e = effects.get(g.rater, {})
        scale = float(e.get("scale", 1.0))
        noise = float(e.get("noise", config.grade_noise)) / scale
        precision[i, i] += 1.0 / noise**2
        linear[i] += (g.grade - float(e.get("bias", 0.0))) / scale / noise**2
    ties: list[tuple[int, int]] = []
    decided: list[tuple[int, int]] = []  # (winner, loser)
    for c in ledger.comparisons_given:
        a, b = pos.get(c.key_a), pos.get(c.key_b)
        if a is None or b is None:
            continue
        if c.outcome == "tie":
            ties.append((a, b))
        else:
            decided.append((a, b) if c.outcome == "a" else (b, a))
    for a, b in ties:
        _couple(precision, a, b, 1.0 / config.tie_width**2)
    x = np.asarray(np.linalg.solve(precision, linear), dtype=np.float64)
    if not decided:
        return x, _spread(precision)
    win = np.array([d[0] for d in decided])
    lose = np.array([d[1] for d in decided])
    s = config.comparison_noise
    hessian = precision
    for _ in range(50):
        z = (x[win] - x[lose]) / s
        mills = np.exp(-0.5 * z**2 - 0.5 * np.log(2 * np.pi) - special.log_ndtr(z))
        grad = linear - precision @ x
        np.add.at(grad, win, mills / s)
        np.add.at(grad, lose, -mills / s)
        curv = mills * (z + mills) / s**2  # −d² log Φ / dx², > 0
        hessian = precision.copy()
        for k, (i, j) in enumerate(decided):
            _couple(hessian, i, j, float(curv[k]))
        step = np.linalg.solve(hessian, grad)
        x = x + step
        if float(np.max(np.abs(step))) < 1e-9:
            break
    return x, _spread(hessian)


def shown_posterior(
    region_index: int, ledger: Ledger, model: CostModel, config: EvidenceConfig | None = None
) -> tuple[list[int], FloatArray, FloatArray]:
    """Keys of a region's shown responses (oldest first) with their posterior mean and spread."""
    keys = [r.key for r in ledger.in_region(region_index)]
    mean, std = region_posterior(keys, ledger, model, config)
    return keys, mean, std
