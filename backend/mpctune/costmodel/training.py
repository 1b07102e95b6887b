"""Training a cost-model ensemble on grades and pairwise preferences.

The loss of each member is the weighted mean squared error of its standardised grade
prediction plus, when comparisons are given, a Bradley–Terry (logistic) ranking loss on the
difference of its predicted grades: P(A better than B) = σ((ĝ_A − ĝ_B) / T), with target 1,
0 or 0.5 for a tie.  Members differ in their initial weights and in a bootstrap resample of
the training labels and comparisons.  All members train together, full-batch Adam on one
batched forward pass; each keeps the parameters of its lowest dev loss (early stopping).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from mpctune.costmodel.artifact import library_versions
from mpctune.costmodel.labels import GRADE_MAX, GRADE_MIN, Comparisons, LabelSet
from mpctune.costmodel.metrics import SplitMetrics, split_metrics
from mpctune.costmodel.model import CostModel, GradeScale, TrainingRecord
from mpctune.costmodel.network import EnsembleMLP, Standardiser
from mpctune.costmodel.split import DEV, SPLIT_NAMES, TRAIN, split_comparisons, split_labels
from mpctune.errors import InvalidInputError

# Training runs in float32 (about twice as fast on CPU); the finished model predicts in
# float64 from the same float32 weights, exactly widened.
_TRAIN_DTYPE = torch.float32
# Early stopping looks at the dev loss every few steps: copying the best members' weights
# every step costs more than the step itself on small data sets.
_CHECK_EVERY = 5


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


@contextlib.contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _prepare_labels(labels: LabelSet, config: TrainConfig) -> LabelSet:
    if config.raters is not None:
        labels = labels.select_raters(config.raters, keep_synthetic=config.use_synthetic)
    if not config.use_synthetic:
        human = labels.kinds == "human"
        if not human.any():
            raise InvalidInputError("no human labels and synthetic labels are switched off")
        labels = labels.subset(human)
    scale = np.where(labels.kinds == "synthetic", config.synthetic_weight, 1.0)
    if np.sum(labels.weights * scale) <= 0:
        raise InvalidInputError("all training labels have zero weight")
    return LabelSet(
        labels.features,
        labels.grades,
        raters=labels.raters,
        kinds=labels.kinds,
        weights=labels.weights * scale,
        trajectory_ids=labels.trajectory_ids,
        feature_set=labels.feature_set,
    )


def _prepare_comparisons(
    comparisons: Comparisons | None, labels: LabelSet, config: TrainConfig
) -> Comparisons | None:
    if comparisons is None:
        return None
    if comparisons.features.shape[1] != labels.n_features:
        raise InvalidInputError("comparisons and labels have different numbers of features")
    # Comparisons made on the label set stay linked to its rows only while those rows are
    # unchanged (rater selection or dropping synthetic labels removes rows); otherwise their
    # responses are matched to grades by trajectory id.
    linked = comparisons.linked_to_labels and (
        comparisons.features.shape == labels.features.shape
        and np.array_equal(comparisons.features, labels.features)
    )
    keep = np.ones(len(comparisons), dtype=bool)
    if config.raters is not None:
        keep = np.isin(comparisons.raters, list(config.raters))
    if not keep.any():
        return None
    if linked and keep.all():
        return comparisons
    pruned = Comparisons(
        comparisons.features,
        comparisons.pairs[keep],
        comparisons.outcomes[keep],
        raters=comparisons.raters[keep],
        trajectory_ids=comparisons.trajectory_ids,
    )
    object.__setattr__(pruned, "linked_to_labels", linked)
    return pruned


@dataclass
class _Problem:
    """Tensors of one training run; rows are labels then (unlinked) comparison responses."""

    X: torch.Tensor  # (N, l) standardised inputs
    z: torch.Tensor  # (n,) standardised grades
    at_floor: torch.Tensor  # (n,) bool: grade at the bottom of the scale (censored)
    at_ceiling: torch.Tensor  # (n,) bool: grade at the top of the scale (censored)
    fit_w: torch.Tensor  # (M, n) training weight per member (bootstrap × sample weight)
    dev_w: torch.Tensor  # (n,) dev weights
    pair_a: torch.Tensor  # (k,) row index of A
    pair_b: torch.Tensor  # (k,) row index of B
    pair_t: torch.Tensor  # (k,) target P(A better)
    pair_fit_w: torch.Tensor  # (M, k)
    pair_dev_w: torch.Tensor  # (k,)
    logit_scale: float  # σ_g / T: standardised-grade difference → logit


def _bootstrap(rng: np.random.Generator, mask: NDArray[np.bool_], M: int, on: bool) -> Any:
    counts = np.zeros((M, mask.size))
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return counts
    if not on:
        counts[:, idx] = 1.0
        return counts
    for m in range(M):
        counts[m, idx] = np.bincount(rng.integers(0, idx.size, idx.size), minlength=idx.size)
    return counts


def _problem(
    labels: LabelSet,
    comparisons: Comparisons | None,
    label_split: NDArray[np.int8],
    pair_split: NDArray[np.int8],
    scalers: tuple[Standardiser, GradeScale],
    config: TrainConfig,
    rng: np.random.Generator,
) -> _Problem:
    x_scaler, g_scale = scalers
    M = config.ensemble
    rows = [labels.features]
    offset = len(labels)
    if comparisons is not None and not comparisons.linked_to_labels:
        rows.append(comparisons.features)
    else:
        offset = 0
    X = x_scaler.apply(np.vstack(rows))
    train = label_split == TRAIN
    fit_w = _bootstrap(rng, train, M, config.bootstrap) * labels.weights
    dev_w = np.where(label_split == DEV, labels.weights, 0.0)
    k = 0 if comparisons is None else len(comparisons)
    pairs = np.zeros((k, 2), dtype=np.int64) if comparisons is None else comparisons.pairs
    targets = np.zeros(k) if comparisons is None else comparisons.targets()
    pair_fit = _bootstrap(rng, pair_split == TRAIN, M, config.bootstrap)

    def t(a: Any) -> torch.Tensor:
        return torch.as_tensor(np.asarray(a), dtype=_TRAIN_DTYPE)

    return _Problem(
        X=t(X),
        z=t(g_scale.standardise(labels.grades)),
        at_floor=torch.as_tensor(config.censored & (labels.grades <= GRADE_MIN)),
        at_ceiling=torch.as_tensor(config.censored & (labels.grades >= GRADE_MAX)),
        fit_w=t(fit_w),
        dev_w=t(dev_w),
        pair_a=torch.as_tensor(pairs[:, 0] + offset),
        pair_b=torch.as_tensor(pairs[:, 1] + offset),
        pair_t=t(targets),
        pair_fit_w=t(pair_fit),
        pair_dev_w=t((pair_split == DEV).astype(float)),
        logit_scale=g_scale.scale / config.preference_temperature,
    )


def _weighted_mean(values: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Σ w·v / Σ w along the last axis, 0 where all weights vanish."""
    total = weights.sum(dim=-1)
    return (values * weights).sum(dim=-1) / torch.clamp(total, min=1e-30)


def _losses(out: torch.Tensor, p: _Problem, pref_weight: float) -> tuple[torch.Tensor, ...]:
    """Per-member fit and dev losses (each shape (M,)) from all-row outputs (M, N)."""
    n = p.z.shape[0]
    residual = out[:, :n] - p.z
    # A grade at an end of the scale only bounds the expert's opinion: "0" means "this bad
    # or worse", so predictions beyond the bound are not pulled back.
    residual = torch.where(p.at_floor, torch.clamp(residual, min=0.0), residual)
    residual = torch.where(p.at_ceiling, torch.clamp(residual, max=0.0), residual)
    sq = residual**2
    fit = _weighted_mean(sq, p.fit_w)
    dev = _weighted_mean(sq, p.dev_w)
    if p.pair_t.numel() > 0 and pref_weight > 0:
        logits = (out[:, p.pair_a] - out[:, p.pair_b]) * p.logit_scale
        target = p.pair_t.expand_as(logits)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, target, reduction="none")
        fit = fit + pref_weight * _weighted_mean(bce, p.pair_fit_w)
        dev = dev + pref_weight * _weighted_mean(bce, p.pair_dev_w)
    return fit, dev


def _has_dev(p: _Problem) -> bool:
    return bool(p.dev_w.sum() > 0 or p.pair_dev_w.sum() > 0)


def _fit(p: _Problem, config: TrainConfig, generator: torch.Generator) -> tuple[EnsembleMLP, int]:
    """Full-batch Adam with per-member early stopping; returns the best members, epochs."""
    net = EnsembleMLP(p.X.shape[1], config.ensemble, generator=generator, dtype=_TRAIN_DTYPE)
    best = EnsembleMLP(p.X.shape[1], config.ensemble, dtype=_TRAIN_DTYPE)
    best.load_state_dict(net.state_dict())
    best_loss = torch.full((config.ensemble,), float("inf"), dtype=_TRAIN_DTYPE)
    best_epoch = torch.zeros(config.ensemble, dtype=torch.long)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.learning_rate, foreach=True)
    monitor_dev = _has_dev(p)
    epoch = 0
    for epoch in range(config.max_epochs):
        optimiser.zero_grad(set_to_none=True)
        out = net(p.X)
        fit, dev = _losses(out, p, config.preference_weight)
        if epoch % _CHECK_EVERY == 0:
            monitored = (dev if monitor_dev else fit).detach()
            improved = monitored < best_loss
            if improved.any():
                # Patience restarts only on a real improvement, so a slow creep of the dev
                # loss does not keep a converged ensemble training.
                real = monitored < best_loss * (1.0 - config.min_improvement)
                best.select_members(net, improved)
                best_loss = torch.where(improved, monitored, best_loss)
                best_epoch = torch.where(real, torch.full_like(best_epoch, epoch), best_epoch)
            if bool(torch.all(epoch - best_epoch > config.patience)):
                break
        loss = (fit + config.weight_decay * net.squared_weights()).sum()
        torch.autograd.backward(loss)
        optimiser.step()
    return best, epoch + 1


def _metrics(
    model: CostModel,
    labels: LabelSet,
    comparisons: Comparisons | None,
    label_split: NDArray[np.int8],
    pair_split: NDArray[np.int8],
) -> dict[str, SplitMetrics]:
    predicted = model.predict_grade(labels.features)
    pair_pred: NDArray[np.float64] | None = None
    if comparisons is not None:
        pair_pred = model.predict_grade(comparisons.features)
    out: dict[str, SplitMetrics] = {}
    for code, name in enumerate(SPLIT_NAMES):
        sel = label_split == code
        pairs = None
        if comparisons is not None and pair_pred is not None:
            ps = comparisons.pairs[pair_split == code]
            pairs = (
                pair_pred[ps[:, 0]],
                pair_pred[ps[:, 1]],
                comparisons.targets()[pair_split == code],
            )
        out[name] = split_metrics(predicted[sel], labels.grades[sel], pairs=pairs)
    return out


def train_cost_model(
    labels: LabelSet,
    *,
    comparisons: Comparisons | None = None,
    config: TrainConfig | None = None,
    seed: int,
) -> CostModel:
    """Train an ensemble cost model: features → grade (0–10, higher is better).

    Parameters
    ----------
    labels : LabelSet
        Graded responses (human and synthetic), shape (n, l) features.
    comparisons : Comparisons, optional
        Pairwise preferences trained together with the grades.
    config : TrainConfig, optional
        Training settings; default ``TrainConfig()``.
    seed : int
        Seeds the split, the bootstrap resamples and the initial weights; the same inputs and
        seed give bit-identical models.

    Returns
    -------
    CostModel
        The trained ensemble with per-split metrics and provenance.

    Examples
    --------
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> F = rng.uniform(0, 1, (200, 3))
    >>> labels = LabelSet(F, 10 - 8 * F.mean(axis=1))
    >>> model = train_cost_model(labels, config=TrainConfig(ensemble=2, max_epochs=300), seed=1)
    >>> model.predict_grade(F[:2]).shape
    (2,)
    """
    config = TrainConfig() if config is None else config
    started = time.perf_counter()
    labels = _prepare_labels(labels, config)
    comparisons = _prepare_comparisons(comparisons, labels, config)
    rng = np.random.default_rng(seed)
    label_split = split_labels(
        labels, dev_fraction=config.dev_fraction, test_fraction=config.test_fraction, rng=rng
    )
    pair_split = (
        np.zeros(0, dtype=np.int8)
        if comparisons is None
        else split_comparisons(comparisons, labels, label_split)
    )
    train = label_split == TRAIN
    x_scaler = Standardiser.fit(labels.features[train], labels.weights[train])
    g_scale = GradeScale.fit(labels.grades[train], labels.weights[train])
    problem = _problem(
        labels, comparisons, label_split, pair_split, (x_scaler, g_scale), config, rng
    )
    generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
    with _torch_threads(config.threads):
        net, epochs = _fit(problem, config, generator)
    model = CostModel(
        state=net.plain_state(),
        x_scaler=x_scaler,
        grade_scale=g_scale,
        feature_set=labels.feature_set,
        metrics={},
        provenance={
            "seed": seed,
            "config": config.to_dict(),
            "training_set": labels.summary(),
            "n_comparisons": 0 if comparisons is None else len(comparisons),
            "epochs": epochs,
            "train_seconds": time.perf_counter() - started,
            "versions": library_versions(),
        },
    )
    record = TrainingRecord(
        given=labels.grades.copy(),
        predicted=np.clip(model.predict_grade(labels.features), GRADE_MIN, GRADE_MAX),
        split=label_split.copy(),
        raters=labels.raters.copy(),
        kinds=labels.kinds.copy(),
    )
    metrics = _metrics(model, labels, comparisons, label_split, pair_split)
    return replace(model, metrics=metrics, record=record)
