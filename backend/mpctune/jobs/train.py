"""The ``train`` job: the stored labels (and comparisons) → a versioned cost model."""

from __future__ import annotations

from typing import Any

import numpy as np

from mpctune.conventions import SPLIT_NAMES
from mpctune.errors import InvalidInputError
from mpctune.jobs.params import TrainParams
from mpctune.jobs.progress import ProgressReporter
from mpctune.labelling import MIN_LABELS
from mpctune.store import Store, TrainingSet

JSON = dict[str, Any]


def _label_set(ts: TrainingSet, *, synthesise: bool, seed: int) -> tuple[Any, int]:
    """The stored labels, plus (``synthesise``) labels synthesised for clearly unacceptable
    features by the modelled expert from the human grades; returns (LabelSet, n synthesised).
    """
    from mpctune.costmodel import LabelSet
    from mpctune.expert import synthesize_labels
    from mpctune.features import feature_set_by_name

    fs = feature_set_by_name(ts.feature_set, ts.feature_version)
    human = np.array([k == "human" for k in ts.kinds], dtype=bool)
    F, grades = ts.features, ts.grades
    raters, kinds = [str(r) for r in ts.rater_ids], list(ts.kinds)
    weights, ids = np.ones(len(grades)), ts.trajectory_ids
    n_synth = 0
    if synthesise and human.sum() >= MIN_LABELS:
        rng = np.random.default_rng(seed)
        synth = synthesize_labels(F[human], rng, grades=grades[human], feature_set=fs)
        n_synth = len(synth)
        F, grades = np.vstack([F, synth.features]), np.concatenate([grades, synth.grades])
        raters += ["label-synthesis"] * n_synth
        kinds += ["synthetic"] * n_synth
        weights = np.concatenate([weights, synth.weights])
        ids = np.concatenate([ids, -np.ones(n_synth, dtype=np.int64)])
    labels = LabelSet(
        F, grades, raters=raters, kinds=kinds, weights=weights, trajectory_ids=ids, feature_set=fs
    )
    return labels, n_synth


def _comparisons(store: Store, ts: TrainingSet) -> Any:
    """The stored comparisons between trajectories of the training set's feature set."""
    from mpctune.costmodel import Comparisons

    stored = store.comparisons.list()
    ids = sorted({c.a_id for c in stored} | {c.b_id for c in stored})
    rows: dict[int, int] = {}
    features: list[np.ndarray] = []
    for tid in ids:
        trajectory = store.trajectories.get(tid)
        if trajectory.feature_set == ts.feature_set and len(trajectory.features) == len(
            ts.features[0]
        ):
            rows[tid] = len(features)
            features.append(trajectory.features)
    kept = [c for c in stored if c.a_id in rows and c.b_id in rows]
    if not kept:
        return None
    return Comparisons(
        np.vstack(features),
        [[rows[c.a_id], rows[c.b_id]] for c in kept],
        [c.outcome.value for c in kept],
        raters=[str(c.user_id) for c in kept],
        trajectory_ids=list(rows),
    )


def train_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Train and register a cost model; returns ``{"cost_model_id", "version", "n_labels"}``.

    Raises
    ------
    InvalidInputError
        Fewer than :data:`MIN_LABELS` labels to train on.
    """
    from mpctune.costmodel import TrainConfig, train_cost_model
    from mpctune.costmodel.raters import train_with_rater_effects

    params = TrainParams.model_validate(args)
    ts = store.labels.training_set(include_synthetic=params.use_synthetic)
    if len(ts.grades) < MIN_LABELS:
        raise InvalidInputError(
            f"only {len(ts.grades)} labels to train on; grade at least {MIN_LABELS} responses"
        )
    progress(0.05, f"training on {len(ts.grades)} labels")
    labels, n_synth = _label_set(ts, synthesise=params.use_synthetic, seed=params.seed)
    comparisons = _comparisons(store, ts)
    config = TrainConfig(
        ensemble=params.ensemble,
        use_synthetic=params.use_synthetic,
        test_fraction=params.test_fraction,
    )
    if params.rater_effects:
        progress(0.1, "training with rater effects (bias, scale and noise per calibrator)")
        model = train_with_rater_effects(
            labels, comparisons=comparisons, config=config, seed=params.seed
        )
    else:
        model = train_cost_model(labels, comparisons=comparisons, config=config, seed=params.seed)
    progress(0.95, "registering the model")
    # Per stored label (synthesised rows, appended last, have no label id).
    split = [] if model.record is None else [SPLIT_NAMES[int(s)] for s in model.record.split]
    split = split[: len(ts.label_ids)]
    provenance = {
        **model.provenance,
        "job_id": job_id,
        "seed": params.seed,
        "label_ids": ts.label_ids.tolist(),
        "splits": split,
        "n_comparisons": 0 if comparisons is None else len(comparisons),
        "n_synthesised": n_synth,
    }
    record = store.cost_models.add(
        params.cost_model_name,
        model.to_bytes(),
        metrics={name: m.to_dict() for name, m in model.metrics.items()},
        feature_set=ts.feature_set,
        provenance=provenance,
        n_labels=len(ts.grades),
    )
    return {"cost_model_id": record.id, "version": record.version, "n_labels": record.n_labels}
