"""Train/dev/test split by response, so repeated grades of one response never straddle splits."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mpctune.conventions import SPLIT_NAMES as SPLIT_NAMES  # re-exported (was defined here)
from mpctune.costmodel.labels import Comparisons, LabelSet
from mpctune.errors import InvalidInputError

TRAIN, DEV, TEST = 0, 1, 2  # the codes of SPLIT_NAMES


@dataclass(frozen=True)
class Split:
    """Which split each label and each comparison belongs to.

    Attributes
    ----------
    labels : ndarray of int8, shape (n,)
        0 train, 1 dev, 2 test per label.
    pairs : ndarray of int8, shape (k,)
        Per comparison: train when both responses are in train, test when either is in test,
        dev otherwise.
    """

    labels: NDArray[np.int8]
    pairs: NDArray[np.int8]


def _group_keys(labels: LabelSet) -> NDArray[np.int64]:
    """Trajectory id where known, else a distinct negative key per row."""
    rows = np.arange(len(labels), dtype=np.int64)
    return np.where(labels.trajectory_ids >= 0, labels.trajectory_ids, -(rows + 1))


def split_labels(
    labels: LabelSet,
    *,
    dev_fraction: float,
    test_fraction: float,
    rng: np.random.Generator,
    synthetic_in_train: bool = True,
) -> NDArray[np.int8]:
    """Assign labels to splits by response (seeded).

    Parameters
    ----------
    labels : LabelSet
        The labels; grades sharing a trajectory id go to the same split.
    dev_fraction, test_fraction : float
        Shares of the responses held out for early stopping and for testing.
    rng : numpy.random.Generator
        Source of the permutation.
    synthetic_in_train : bool
        Put all synthetic labels in train (they give coverage, not evidence of fit).

    Returns
    -------
    ndarray of int8, shape (n,)
        0 train, 1 dev, 2 test.
    """
    if not (0.0 <= dev_fraction < 1 and 0.0 <= test_fraction < 1):
        raise InvalidInputError("dev and test fractions must lie in [0, 1)")
    if dev_fraction + test_fraction >= 1.0:
        raise InvalidInputError("dev and test fractions must leave a training split")
    keys = _group_keys(labels)
    eligible = labels.kinds != "synthetic" if synthetic_in_train else np.ones(len(labels), bool)
    groups = np.unique(keys[eligible])
    groups = groups[rng.permutation(groups.size)]
    n_test = round(test_fraction * groups.size)
    n_dev = round(dev_fraction * groups.size)
    if groups.size - n_test - n_dev < 1:
        n_test, n_dev = 0, 0
    out = np.full(len(labels), TRAIN, dtype=np.int8)
    out[np.isin(keys, groups[:n_test]) & eligible] = TEST
    out[np.isin(keys, groups[n_test : n_test + n_dev]) & eligible] = DEV
    return out


def split_comparisons(
    comparisons: Comparisons, labels: LabelSet, label_split: NDArray[np.int8]
) -> NDArray[np.int8]:
    """The split of each comparison, following the splits of its responses' grades.

    A response whose trajectory was not graded counts as training data.
    """
    if comparisons.linked_to_labels:
        if comparisons.features.shape != labels.features.shape or not np.array_equal(
            comparisons.features, labels.features
        ):
            raise InvalidInputError("comparisons were made on another label set")
        row_split = label_split
    else:
        row_split = np.full(comparisons.features.shape[0], TRAIN, dtype=np.int8)
        known = labels.trajectory_ids >= 0
        by_id = dict(
            zip(labels.trajectory_ids[known].tolist(), label_split[known].tolist(), strict=True)
        )
        for i, tid in enumerate(comparisons.trajectory_ids.tolist()):
            if tid >= 0:
                row_split[i] = by_id.get(tid, TRAIN)
    a = row_split[comparisons.pairs[:, 0]]
    b = row_split[comparisons.pairs[:, 1]]
    out = np.where((a == TEST) | (b == TEST), TEST, np.where((a == DEV) | (b == DEV), DEV, TRAIN))
    return out.astype(np.int8)
