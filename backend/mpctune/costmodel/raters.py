"""Rater effects: per-calibrator bias, scale and noise, fitted jointly with the network.

Calibrators grade on their own scales: one is lenient, another harsh, one spreads grades
widely, another keeps them near the middle, and some are noisier than others.  Pooling
their raw grades teaches the network a blur of all of them.  Here every human grade is
modelled as

.. math::

    y_{ir} = a_r + b_r \\, g(x_i) + \\varepsilon_{ir}, \\qquad
    \\varepsilon_{ir} \\sim \\mathcal N(0, \\sigma_r^2),

with ``g`` the network's consensus grade, ``a_r`` the rater's bias, ``b_r > 0`` their scale
and ``σ_r`` their noise.  :func:`train_with_rater_effects` alternates:

1. train the network on the current corrected grades ``(y − a_r)/b_r`` (first pass: raw);
2. regress each rater's grades on the network's prediction (weighted least squares) for
   ``a_r, b_r``; estimate ``σ_r`` from the rater's *repeat probes* (responses they graded
   more than once: the pooled within-response spread, free of any model error) or, with
   too few repeats, from the regression residuals;
3. normalise so the effects average to the identity (or pin a named reference rater) —
   the latent scale is otherwise arbitrary.

Each corrected grade then weighs ``(σ₀·b_r/σ_r)²`` (its inverse variance relative to a
nominal noise ``σ₀``), so a noisy rater counts less than a careful one, and grades as a
whole count less against comparisons and synthetic labels when every rater is noisy.
Comparisons do not depend on ``a_r`` and ``b_r``; they pin the ordering of the latent scale
in training and, per rater, their agreement with the finished model is reported.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from mpctune.conventions import GRADE_MAX, GRADE_MIN
from mpctune.costmodel.config import TrainConfig
from mpctune.costmodel.labels import Comparisons, LabelSet
from mpctune.costmodel.model import CostModel
from mpctune.costmodel.training import train_cost_model
from mpctune.errors import InvalidInputError

FloatArray = NDArray[np.float64]
NoiseSource = Literal["repeats", "residuals", "reference"]

#: Noise [grade points] of a label weighing 1 (a careful calibrator's usual spread).
NOMINAL_NOISE = 0.4
#: Repeat degrees of freedom from which a rater's noise is taken from repeats alone.
MIN_REPEAT_DOF = 4
_NOISE_FLOOR = 0.05  # grade points: a zero spread of a few repeats is luck, not precision
_WEIGHT_BOUNDS = (0.05, 4.0)


@dataclass(frozen=True)
class RaterEffect:
    """One rater's grading habits: ``grade ≈ bias + scale·g(x) ± noise``.

    Attributes
    ----------
    rater : str
        Rater id.
    bias : float
        ``a_r`` [grade points].
    scale : float
        ``b_r`` (dimensionless, > 0).
    noise : float
        ``σ_r`` [grade points].
    n_labels : int
        Human grades of this rater.
    repeat_dof : int
        Degrees of freedom of the repeat-probe noise estimate (grades minus distinct
        responses among repeated ones).
    noise_source : {"repeats", "residuals", "reference"}
        Where ``noise`` comes from.
    pair_agreement : float or None
        Share of this rater's comparisons the finished model orders the same way.
    """

    rater: str
    bias: float
    scale: float
    noise: float
    n_labels: int
    repeat_dof: int
    noise_source: NoiseSource
    pair_agreement: float | None = None

    @property
    def weight(self) -> float:
        """Training weight of one corrected grade: ``(σ₀·b/σ)²``, bounded."""
        w = (NOMINAL_NOISE * self.scale / max(self.noise, _NOISE_FLOOR)) ** 2
        return float(np.clip(w, *_WEIGHT_BOUNDS))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (with the derived ``weight``)."""
        return {**self.__dict__, "weight": self.weight}


@dataclass(frozen=True)
class RaterEffects:
    """The effects of every human rater of a label set.

    Attributes
    ----------
    effects : dict of str to RaterEffect
        By rater id.
    reference : str or None
        Rater pinned to ``a = 0, b = 1``; None: effects normalised to average the identity.
    """

    effects: dict[str, RaterEffect]
    reference: str | None = None

    def __getitem__(self, rater: str) -> RaterEffect:
        return self.effects[rater]

    def correct(self, labels: LabelSet) -> LabelSet:
        """Grades mapped to the consensus scale, ``(y − a_r)/b_r`` clipped to [0, 10], and
        weighted by each rater's inverse noise; synthetic labels and unknown raters as given."""
        grades = labels.grades.copy()
        weights = labels.weights.copy()
        for rater, effect in self.effects.items():
            sel = (labels.raters == rater) & (labels.kinds == "human")
            # A grade at an end of the scale stays there: it is censored, not a value.
            inside = sel & (grades > GRADE_MIN) & (grades < GRADE_MAX)
            grades[inside] = (grades[inside] - effect.bias) / effect.scale
            weights[sel] *= effect.weight
        return LabelSet(
            labels.features,
            np.clip(grades, GRADE_MIN, GRADE_MAX),
            raters=labels.raters,
            kinds=labels.kinds,
            weights=weights,
            trajectory_ids=labels.trajectory_ids,
            feature_set=labels.feature_set,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "reference": self.reference,
            "raters": {r: e.to_dict() for r, e in self.effects.items()},
        }


def repeat_noise(labels: LabelSet, rater: str) -> tuple[float, int]:
    """Pooled within-response standard deviation of one rater's repeated grades.

    Returns
    -------
    sigma : float
        ``sqrt(Σ (y − ȳ_response)² / dof)`` [grade points]; NaN when ``dof == 0``.
    dof : int
        Grades of repeated responses minus the number of those responses.
    """
    sel = (labels.raters == rater) & (labels.kinds == "human") & (labels.trajectory_ids >= 0)
    ids, grades = labels.trajectory_ids[sel], labels.grades[sel]
    if ids.size == 0:
        return float("nan"), 0
    _, inverse, counts = np.unique(ids, return_inverse=True, return_counts=True)
    means = np.bincount(inverse, weights=grades) / counts
    dof = int(np.sum(counts - 1))
    if dof == 0:
        return float("nan"), 0
    ss = float(np.sum((grades - means[inverse]) ** 2))
    return float(np.sqrt(ss / dof)), dof


def _regress(y: FloatArray, g: FloatArray, bounds: tuple[float, float]) -> tuple[float, float]:
    """Least-squares ``y ≈ a + b·g`` with ``b`` clipped to ``bounds`` (a refitted)."""
    if np.ptp(g) < 1e-9:
        return float(np.mean(y - g)), 1.0
    b = float(np.cov(g, y, bias=True)[0, 1] / np.var(g))
    b = float(np.clip(b, *bounds))
    return float(np.mean(y) - b * np.mean(g)), b


def fit_rater_effects(
    labels: LabelSet,
    latent: FloatArray,
    *,
    reference: str | None = None,
    min_labels: int = 8,
    scale_bounds: tuple[float, float] = (0.25, 4.0),
) -> RaterEffects:
    """Bias, scale and noise of each human rater given the consensus grades ``latent``.

    Parameters
    ----------
    labels : LabelSet
        Grades (raw, as the raters gave them), n rows.
    latent : ndarray, shape (n,)
        The network's consensus grade of each row [grade points].
    reference : str, optional
        Pin this rater to ``a = 0, b = 1`` (others relative to them); default: normalise so
        the label-weighted mean bias is 0 and the mean log scale is 0.
    min_labels : int
        Raters with fewer uncensored grades keep ``a = 0, b = 1`` (too little to fit).
    scale_bounds : (float, float)
        Range of ``b``.

    Returns
    -------
    RaterEffects
    """
    latent = np.asarray(latent, dtype=np.float64)
    if latent.shape != (len(labels),):
        raise InvalidInputError(f"latent must have shape ({len(labels)},), got {latent.shape}")
    if reference is not None and reference not in set(labels.raters.tolist()):
        raise InvalidInputError(f"reference rater {reference!r} has no labels")
    human = labels.kinds == "human"
    raw: dict[str, tuple[float, float, float, int, int, NoiseSource]] = {}
    for rater in sorted(set(labels.raters[human].tolist())):
        sel = human & (labels.raters == rater)
        fit = sel & (labels.grades > GRADE_MIN) & (labels.grades < GRADE_MAX)
        a, b = 0.0, 1.0
        if int(fit.sum()) >= min_labels:
            a, b = _regress(labels.grades[fit], latent[fit], scale_bounds)
        sigma, dof = repeat_noise(labels, rater)
        source: NoiseSource = "repeats"
        if dof < MIN_REPEAT_DOF:
            resid = labels.grades[fit] - a - b * latent[fit]
            n_fit = int(fit.sum())
            sigma = float(np.sqrt(np.sum(resid**2) / max(n_fit - 2, 1))) if n_fit > 2 else np.nan
            source = "residuals"
            if not np.isfinite(sigma):
                sigma, source = NOMINAL_NOISE, "reference"
        raw[rater] = (a, b, max(sigma, _NOISE_FLOOR), int(sel.sum()), dof, source)
    a0, b0 = _normaliser(raw, reference)
    # Re-expressing the latent scale as g' = a0 + b0·g keeps every rater's mapping:
    # y = a + b·g = (a − b·a0/b0) + (b/b0)·g'.
    effects = {
        r: RaterEffect(r, a - b * a0 / b0, b / b0, s, n, dof, src)
        for r, (a, b, s, n, dof, src) in raw.items()
    }
    return RaterEffects(effects, reference)


def _normaliser(
    raw: dict[str, tuple[float, float, float, int, int, NoiseSource]], reference: str | None
) -> tuple[float, float]:
    """``(a0, b0)`` of the latent rescaling that pins the reference or averages to identity."""
    if not raw:
        return 0.0, 1.0
    if reference is not None:
        return raw[reference][0], raw[reference][1]
    n = np.array([v[3] for v in raw.values()], dtype=np.float64)
    a = np.array([v[0] for v in raw.values()])
    b = np.array([v[1] for v in raw.values()])
    return float(n @ a / n.sum()), float(np.exp(n @ np.log(b) / n.sum()))


def _pair_agreement(model: CostModel, comparisons: Comparisons, rater: str) -> float | None:
    sel = (comparisons.raters == rater) & (comparisons.outcomes != "tie")
    if not sel.any():
        return None
    g = model.predict_grade(comparisons.features)
    pairs = comparisons.pairs[sel]
    model_a = g[pairs[:, 0]] > g[pairs[:, 1]]
    return float(np.mean(model_a == (comparisons.outcomes[sel] == "a")))


def train_with_rater_effects(
    labels: LabelSet,
    *,
    comparisons: Comparisons | None = None,
    config: TrainConfig | None = None,
    seed: int,
    rounds: int = 2,
    reference: str | None = None,
) -> CostModel:
    """Train a cost model with rater effects fitted alternately (module docstring).

    Parameters
    ----------
    labels : LabelSet
        Raw grades of one or more raters (plus synthetic labels).
    comparisons : Comparisons, optional
        Pairwise preferences (trained as in :func:`train_cost_model`).
    config : TrainConfig, optional
        Network training settings.
    seed : int
        Seeds every training pass (same inputs, same model).
    rounds : int
        Effect re-estimations after the first pass (≥ 1); each costs one more training.
    reference : str, optional
        Rater pinned to ``a = 0, b = 1``.

    Returns
    -------
    CostModel
        Trained on the corrected grades; ``provenance["rater_effects"]`` holds the effects
        of the last estimate, ``provenance["rater_rounds"]`` the number of rounds.
    """
    if rounds < 1:
        raise InvalidInputError(f"rounds must be ≥ 1, got {rounds}")
    model = train_cost_model(labels, comparisons=comparisons, config=config, seed=seed)
    effects = RaterEffects({}, reference)
    for _ in range(rounds):
        effects = fit_rater_effects(
            labels, model.predict_grade(labels.features), reference=reference
        )
        model = train_cost_model(
            effects.correct(labels), comparisons=comparisons, config=config, seed=seed
        )
    # The last fit's effects are reported against the model that was trained on them.
    if comparisons is not None:
        effects = RaterEffects(
            {
                r: replace(e, pair_agreement=_pair_agreement(model, comparisons, r))
                for r, e in effects.effects.items()
            },
            reference,
        )
    provenance = {**model.provenance, "rater_effects": effects.to_dict(), "rater_rounds": rounds}
    return replace(model, provenance=provenance)
