"""Settings of cost-model training."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from mpctune.errors import InvalidInputError


@dataclass(frozen=True)
class TrainConfig:
    """Settings of :func:`train_cost_model`.

    Attributes
    ----------
    ensemble : int
        Number of members M (≥ 1).
    max_epochs, patience : int
        Full-batch Adam steps at most; stop once no member improved its dev loss by more
        than ``min_improvement`` (relative) for ``patience`` steps.  Each member keeps its
        weights of lowest dev loss.
    min_improvement : float
        Relative decrease of the dev loss that counts as progress for ``patience``.
    learning_rate, weight_decay : float
        Adam step size; L2 penalty on the weights (per member, added to its loss).
    preference_weight : float
        Weight of the mean ranking loss beside the mean regression loss.
    preference_temperature : float
        T [grade points]: a grade difference of T means odds e : 1 that A is preferred.
    dev_fraction, test_fraction : float
        Shares of graded responses held out for early stopping and for test metrics.
    bootstrap : bool
        Resample training labels and comparisons per member.
    use_synthetic : bool
        Train on synthetic labels (from label synthesis) as well as on human grades.
    synthetic_weight : float
        Multiplier on the sample weights of synthetic labels.
    censored : bool
        Treat grades of exactly 0 or 10 as censored at the scale's ends: the regression loss
        ignores predictions below 0 for a 0 (above 10 for a 10), so the model keeps ranking
        responses worse than anything graded above 0 instead of flattening out there.
    raters : tuple of str or None
        Train only on these raters' grades and comparisons (synthetic labels stay); None pools
        all raters.
    threads : int
        torch intra-op threads while training (1 keeps results bit-reproducible).
    """

    ensemble: int = 5
    max_epochs: int = 3000
    patience: int = 150
    min_improvement: float = 1e-3
    learning_rate: float = 0.01
    weight_decay: float = 1e-4
    preference_weight: float = 1.0
    preference_temperature: float = 1.0
    dev_fraction: float = 0.15
    test_fraction: float = 0.15
    bootstrap: bool = True
    use_synthetic: bool = True
    synthetic_weight: float = 1.0
    censored: bool = True
    raters: tuple[str, ...] | None = None
    threads: int = 1

    def __post_init__(self) -> None:
        if self.ensemble < 1 or self.max_epochs < 1 or self.patience < 1 or self.threads < 1:
            raise InvalidInputError("ensemble, max_epochs, patience and threads must be ≥ 1")
        if self.learning_rate <= 0 or self.preference_temperature <= 0:
            raise InvalidInputError("learning rate and preference temperature must be > 0")
        if min(self.weight_decay, self.preference_weight, self.synthetic_weight) < 0 or not (
            0.0 <= self.min_improvement < 1.0
        ):
            raise InvalidInputError("weights of loss terms must be ≥ 0")
        fractions = (self.dev_fraction, self.test_fraction)
        if min(fractions) < 0 or sum(fractions) >= 1:
            raise InvalidInputError("dev and test fractions must be ≥ 0 and leave a train split")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        out = asdict(self)
        out["raters"] = None if self.raters is None else list(self.raters)
        return out
