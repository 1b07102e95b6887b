"""The shared conventions (:mod:`mpctune.conventions`) are the ones each layer uses."""

from __future__ import annotations

import doctest

import mpctune.conventions as conventions
from mpctune.conventions import GRADE_MAX, GRADE_MIN, N_REGIONS, SETTLING_BAND, SPLIT_NAMES
from mpctune.plant import REGION_FUELS, REGION_SPEEDS, default_regions
from mpctune.plant.regions import region_thetas


def test_region_count_is_the_plants_grid() -> None:
    assert len(REGION_SPEEDS) * len(REGION_FUELS) == N_REGIONS
    assert region_thetas().shape == (N_REGIONS, 2)
    assert [r.index for r in default_regions().regions] == list(range(N_REGIONS))


def test_every_layer_reads_the_one_definition() -> None:
    from mpctune.costmodel import labels, split
    from mpctune.features import EXTENDED, PAPER_8
    from mpctune.jobs import params, train
    from mpctune.labelling import report
    from mpctune.store import labels as store_labels
    from mpctune.store import trajectories

    assert (labels.GRADE_MIN, labels.GRADE_MAX) == (GRADE_MIN, GRADE_MAX) == (0.0, 10.0)
    assert (store_labels.GRADE_MIN, store_labels.GRADE_MAX) == (GRADE_MIN, GRADE_MAX)
    assert split.SPLIT_NAMES is train.SPLIT_NAMES is report.SPLIT_NAMES is SPLIT_NAMES
    assert [SPLIT_NAMES[c] for c in (split.TRAIN, split.DEV, split.TEST)] == list(SPLIT_NAMES)
    assert params.N_REGIONS == trajectories.N_REGIONS == N_REGIONS
    assert EXTENDED.params.band == PAPER_8.params.band == SETTLING_BAND


def test_docstring_example() -> None:
    assert doctest.testmod(conventions).failed == 0
