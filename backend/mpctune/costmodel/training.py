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
from dataclasses import replace
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from mpctune.conventions import GRADE_MAX, GRADE_MIN, SPLIT_NAMES
from mpctune.costmodel.artifact import library_versions
from mpctune.costmodel.config import TrainConfig
from mpctune.costmodel.labels import Comparisons, LabelSet
from mpctune.costmodel.metrics import SplitMetrics, split_metrics
from mpctune.costmodel.model import CostModel, GradedRange, GradeScale, TrainingRecord
from mpctune.costmodel.network import EnsembleMLP, Standardiser
from mpctune.costmodel.objective import (
    TRAIN_DTYPE,
    Problem,
    build_problem,
    has_dev,
    losses,
    prepare_comparisons,
    prepare_labels,
)
from mpctune.costmodel.split import TRAIN, split_comparisons, split_labels

# Early stopping looks at the dev loss every few steps: copying the best members' weights
# every step costs more than the step itself on small data sets.
_CHECK_EVERY = 5


@contextlib.contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _fit(p: Problem, config: TrainConfig, generator: torch.Generator) -> tuple[EnsembleMLP, int]:
    """Full-batch Adam with per-member early stopping; returns the best members, epochs."""
    net = EnsembleMLP(p.X.shape[1], config.ensemble, generator=generator, dtype=TRAIN_DTYPE)
    best = EnsembleMLP(p.X.shape[1], config.ensemble, dtype=TRAIN_DTYPE)
    best.load_state_dict(net.state_dict())
    best_loss = torch.full((config.ensemble,), float("inf"), dtype=TRAIN_DTYPE)
    best_epoch = torch.zeros(config.ensemble, dtype=torch.long)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.learning_rate, foreach=True)
    monitor_dev = has_dev(p)
    epoch = 0
    for epoch in range(config.max_epochs):
        optimiser.zero_grad(set_to_none=True)
        out = net(p.X)
        fit, dev = losses(out, p, config.preference_weight)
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


def label_synthesis_notice(labels: LabelSet) -> dict[str, Any]:
    """Whether synthetic labels train the model, how many, and a message saying so.

    Label synthesis changes what the model learns far from the graded responses; a job and
    the model page show this notice (from ``provenance["label_synthesis"]``) rather than
    switching it on silently.
    """
    synthetic = labels.kinds == "synthetic"
    n_syn, n_human = int(synthetic.sum()), int((~synthetic).sum())
    weight = float(labels.weights[synthetic].sum()) if n_syn else 0.0
    message = (
        f"label synthesis on: {n_syn} synthetic labels (total weight {weight:.1f}) "
        f"beside {n_human} human grades"
        if n_syn
        else f"label synthesis off: trained on {n_human} human grades only"
    )
    return {"active": n_syn > 0, "n_synthetic": n_syn, "weight": weight, "message": message}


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
    labels = prepare_labels(labels, config)
    comparisons = prepare_comparisons(comparisons, labels, config)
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
    problem = build_problem(
        labels, comparisons, label_split, pair_split, (x_scaler, g_scale), config, rng
    )
    generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
    with _torch_threads(config.threads):
        net, epochs = _fit(problem, config, generator)
    human = labels.kinds != "synthetic"
    graded = labels.features[train & human] if (train & human).any() else labels.features[human]
    model = CostModel(
        state=net.plain_state(),
        graded_range=GradedRange.fit(graded) if len(graded) else None,
        x_scaler=x_scaler,
        grade_scale=g_scale,
        feature_set=labels.feature_set,
        metrics={},
        provenance={
            "seed": seed,
            "config": config.to_dict(),
            "training_set": labels.summary(),
            "n_comparisons": 0 if comparisons is None else len(comparisons),
            "label_synthesis": label_synthesis_notice(labels),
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
