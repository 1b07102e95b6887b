"""Label synthesis (the paper's Sec. III-C-1): a modelled expert for clearly bad features.

Calibrators mostly see responses that are close to acceptable, yet the tuner explores the
whole feature space, so the cost model needs coverage far outside the rated data.  As in the
paper, labels for clearly unacceptable features are synthesised by a modelled expert who
penalises monotonically.  The rule, for features where larger is worse (all of ours):

1. *acceptable envelope*: ``hi_j`` is the largest value of feature ``j`` among rated
   responses graded ≥ ``accept_grade`` (all rated responses if none or no grades given);
   ``s_j`` is the spread of feature ``j`` over the rated responses (10–90 % range, floored
   at 5 % of the feature's cap);
2. *clearly unacceptable* starts at ``c_j = hi_j + margin·s_j`` (2 spreads by default);
3. a synthetic sample copies an acceptable rated response and pushes 1–3 random features
   (among those whose threshold is below their cap) to ``c_j + s_j·U(0, max_excess)``,
   clipped to the cap;
4. its grade is ``edge_grade·exp(−decay·Σ_j max(0, f_j − c_j)/s_j)`` — strictly decreasing
   as any feature beyond its threshold gets worse, at most ``edge_grade``.

Each synthetic label carries the training weight ``weight`` (a fraction of a human label).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.features import EXTENDED, FeatureSet

FloatArray = NDArray[np.float64]

#: Caps on synthesised feature values by unit (a % over 200 or effort over 60 says nothing
#: more); settling times are capped at the window plus the failure penalty.
_UNIT_CAPS = {"%": 200.0, "10 %": 60.0, "s": 10.0}


@dataclass(frozen=True)
class LabelSynthesis:
    """Configuration of label synthesis (rule in the module docstring).

    Parameters
    ----------
    enabled : bool
        Switch; when off, :func:`synthesize_labels` returns an empty set.
    n : int
        Number of synthetic labels.
    weight : float
        Training weight of each synthetic label (human labels weigh 1).
    accept_grade : float
        Rated responses graded at least this define the acceptable envelope.
    margin : float
        Distance beyond the envelope where "clearly unacceptable" starts [spreads].  The
        envelope is the largest value among a few dozen acceptable responses, so it
        underestimates how far an acceptable response can reach; at 0.5 spreads (the first
        setting) one in ten of the best random responses already lay in the synthetic
        region and was taught to be bad.  Two spreads keeps the synthetic labels where no
        acceptable response was graded, and ranked the good responses better for each of
        the five simulated calibrators (README, "Label synthesis").
    edge_grade : float
        Grade at the clearly-unacceptable threshold.
    decay : float
        Fall of the log-grade per spread of excess.
    max_excess : float
        Largest push beyond the threshold [spreads].
    caps : mapping of str → float
        Per-feature caps overriding the unit caps.
    """

    enabled: bool = True
    n: int = 200
    weight: float = 0.3
    accept_grade: float = 6.0
    margin: float = 2.0
    edge_grade: float = 3.0
    decay: float = 0.7
    max_excess: float = 4.0
    caps: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.n < 0 or self.weight < 0.0 or self.margin < 0.0 or self.max_excess <= 0.0:
            raise InvalidInputError("n, weight, margin must be ≥ 0 and max_excess > 0")
        if not 0.0 <= self.edge_grade <= 10.0 or self.decay <= 0.0:
            raise InvalidInputError("edge_grade must lie in [0, 10] and decay be positive")


@dataclass(frozen=True, eq=False)
class SynthesizedLabels:
    """Synthetic labels: features (m, l), grades (m,), weights (m,), kind ``"synthetic"``.

    ``thresholds`` (l,) and ``spreads`` (l,) are the ``c_j`` and ``s_j`` of the rule.
    """

    features: FloatArray
    grades: FloatArray
    weights: FloatArray
    thresholds: FloatArray
    spreads: FloatArray
    kind: str = "synthetic"

    def __len__(self) -> int:
        return int(self.grades.size)


@dataclass(frozen=True)
class SynthesisRule:
    """The fitted rule: thresholds ``c`` (l,), spreads ``s`` (l,), edge grade and decay."""

    thresholds: FloatArray
    spreads: FloatArray
    edge_grade: float
    decay: float

    def grade(self, F: ArrayLike) -> FloatArray:
        """Synthetic grade of each row of ``F`` (n, l): monotone decreasing beyond ``c``."""
        excess = np.maximum(np.asarray(F, dtype=np.float64) - self.thresholds, 0.0)
        return np.asarray(self.edge_grade * np.exp(-self.decay * (excess / self.spreads).sum(1)))


def _rated(F_rated: ArrayLike, grades: ArrayLike | None, fs: FeatureSet) -> FloatArray:
    F = np.asarray(F_rated, dtype=np.float64)
    if F.ndim != 2 or F.shape[0] == 0 or F.shape[1] != fs.size:
        raise InvalidInputError(f"F_rated must have shape (n ≥ 1, {fs.size}), got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise InvalidInputError("F_rated contains NaN or inf")
    if grades is not None:
        g = np.asarray(grades, dtype=np.float64)
        if g.shape != (F.shape[0],):
            raise InvalidInputError(f"grades must have shape ({F.shape[0]},)")
        if not np.all((g >= 0.0) & (g <= 10.0)):  # also refuses NaN
            raise InvalidInputError("grades must lie in [0, 10]")
    return F


def fit_rule(
    F_rated: ArrayLike,
    grades: ArrayLike | None = None,
    *,
    config: LabelSynthesis | None = None,
    feature_set: FeatureSet = EXTENDED,
) -> tuple[SynthesisRule, FloatArray]:
    """The synthesis rule for these rated responses, and the acceptable rows it starts from.

    Returns
    -------
    rule : SynthesisRule
    acceptable : ndarray, shape (k, l)
        The rated rows graded at least ``accept_grade`` (all rows when none are).
    """
    cfg = config or LabelSynthesis()
    F = _rated(F_rated, grades, feature_set)
    ok = np.ones(F.shape[0], dtype=bool)
    if grades is not None:
        ok = np.asarray(grades, dtype=np.float64) >= cfg.accept_grade
        if not ok.any():
            ok[:] = True
    acceptable = F[ok]
    floor = np.array([0.05 * _cap(feature_set, j, cfg) for j in range(feature_set.size)])
    spread = np.maximum(np.percentile(F, 90, axis=0) - np.percentile(F, 10, axis=0), floor)
    thresholds = acceptable.max(axis=0) + cfg.margin * spread
    return SynthesisRule(thresholds, spread, cfg.edge_grade, cfg.decay), acceptable


def _cap(fs: FeatureSet, j: int, cfg: LabelSynthesis) -> float:
    name = fs.names[j]
    if name in cfg.caps:
        return float(cfg.caps[name])
    if name.endswith("settling_time"):
        return 5.0 + fs.params.failure_penalty
    return _UNIT_CAPS.get(fs.units[j], 100.0)


def synthesize_labels(
    F_rated: ArrayLike,
    rng: np.random.Generator,
    *,
    grades: ArrayLike | None = None,
    config: LabelSynthesis | None = None,
    feature_set: FeatureSet = EXTENDED,
) -> SynthesizedLabels:
    """Synthesise labels for clearly unacceptable features (rule in the module docstring).

    Parameters
    ----------
    F_rated : array_like, shape (n, l)
        Features of the responses calibrators rated.
    rng : numpy.random.Generator
        Draws the base rows, pushed features and excesses.
    grades : array_like, shape (n,), optional
        Their grades (0–10); without them every rated response counts as acceptable.
    config : LabelSynthesis, optional
        Rule parameters and the on/off switch.
    feature_set : FeatureSet
        Definition of the columns (for the caps).

    Returns
    -------
    SynthesizedLabels
        Empty (m = 0) when synthesis is disabled, or when grades are given and none reaches
        ``accept_grade`` (no acceptable envelope is known yet).

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> F = rng.uniform(0.0, 1.0, (50, 13))
    >>> syn = synthesize_labels(F, rng, grades=rng.uniform(0, 10, 50), config=LabelSynthesis(n=20))
    >>> len(syn), bool(np.all(syn.grades <= 3.0)), float(syn.weights[0])
    (20, True, 0.3)
    """
    cfg = config or LabelSynthesis()
    rule, acceptable = fit_rule(F_rated, grades, config=cfg, feature_set=feature_set)
    n_features = feature_set.size
    # With grades but none acceptable there is no envelope to anchor "clearly unacceptable":
    # synthetic grades up to edge_grade could then rank above the (worse-graded) rated ones.
    nothing_acceptable = grades is not None and not np.any(
        np.asarray(grades, dtype=np.float64) >= cfg.accept_grade
    )
    if not cfg.enabled or cfg.n == 0 or nothing_acceptable:
        empty = np.zeros((0, n_features))
        return SynthesizedLabels(empty, np.zeros(0), np.zeros(0), rule.thresholds, rule.spreads)
    caps = np.array([_cap(feature_set, j, cfg) for j in range(n_features)])
    room = np.flatnonzero(rule.thresholds < caps)  # features that can still get worse
    if room.size == 0:
        raise InvalidInputError("every feature's threshold is at its cap: nothing to synthesise")
    F = acceptable[rng.integers(0, acceptable.shape[0], cfg.n)].copy()
    for row in F:
        k = int(rng.integers(1, min(3, room.size) + 1))
        pushed = rng.choice(room, size=k, replace=False)
        excess = rng.uniform(0.0, cfg.max_excess, k) * rule.spreads[pushed]
        row[pushed] = np.minimum(rule.thresholds[pushed] + excess, caps[pushed])
    grades_syn = rule.grade(F)
    weights = np.full(cfg.n, cfg.weight)
    return SynthesizedLabels(F, grades_syn, weights, rule.thresholds, rule.spreads)
