"""The training objective: the tensors of one run and the per-member losses.

Regression on standardised grades (censored at the ends of the grade scale) plus a
Bradley–Terry ranking loss on comparisons; every member has its own bootstrap weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from mpctune.conventions import GRADE_MAX, GRADE_MIN
from mpctune.costmodel.config import TrainConfig
from mpctune.costmodel.labels import Comparisons, LabelSet
from mpctune.costmodel.model import GradeScale
from mpctune.costmodel.network import Standardiser
from mpctune.costmodel.split import DEV, TRAIN
from mpctune.errors import InvalidInputError

# Training runs in float32 (about twice as fast on CPU); the finished model predicts in
# float64 from the same float32 weights, exactly widened.
TRAIN_DTYPE = torch.float32


def prepare_labels(labels: LabelSet, config: TrainConfig) -> LabelSet:
    """The labels to train on: selected raters, synthetic ones kept or not and re-weighted."""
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


def prepare_comparisons(
    comparisons: Comparisons | None, labels: LabelSet, config: TrainConfig
) -> Comparisons | None:
    """The comparisons to train on (selected raters), or None when none remain."""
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
class Problem:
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
    """(M, n) resample counts of the rows in ``mask`` (ones without bootstrap)."""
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


def build_problem(
    labels: LabelSet,
    comparisons: Comparisons | None,
    label_split: NDArray[np.int8],
    pair_split: NDArray[np.int8],
    scalers: tuple[Standardiser, GradeScale],
    config: TrainConfig,
    rng: np.random.Generator,
) -> Problem:
    """Tensors of one run: standardised inputs and grades, per-member bootstrap weights.

    Rows of ``X`` are the labels, then the responses of comparisons not linked to them.
    """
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
        return torch.as_tensor(np.asarray(a), dtype=TRAIN_DTYPE)

    return Problem(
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


def losses(out: torch.Tensor, p: Problem, pref_weight: float) -> tuple[torch.Tensor, ...]:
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


def has_dev(p: Problem) -> bool:
    """Whether the run has dev labels or dev comparisons to stop early on."""
    return bool(p.dev_w.sum() > 0 or p.pair_dev_w.sum() > 0)
