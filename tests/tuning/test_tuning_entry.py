"""Region entries on the engine stand-in: the manoeuvres, their error and the repair."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from mpctune.errors import InvalidInputError
from mpctune.expert import CALIBRATORS
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.plant.plantset import NAMED_PLANTS
from mpctune.sim import cycle_run
from mpctune.tuning import FeatureCost, toward_default
from mpctune.tuning.entry import (
    ENTRY_FACTOR,
    ENTRY_POWERS,
    entry_errors,
    entry_profile,
    repair_entry,
)

HIFI = NAMED_PLANTS["wahlstrom"]
NERVOUS = Weights(np.eye(4), 10.0 * np.eye(4), 0.01 * np.eye(3))


def test_the_entries_of_a_region_come_from_every_other_grid_point_in_turn() -> None:
    regions = default_regions().regions
    p = entry_profile(3)
    theta = np.column_stack([p.n_e, p.u_delta])
    assert theta.shape == (11 * 200, 2) and np.allclose(np.diff(p.t), 0.02)
    blocks = theta.reshape(11, 200, 2)
    others = [r for r in regions if r.index != 3]
    for block, other in zip(blocks, others, strict=True):
        assert np.all(block[:100] == other.theta) and np.all(block[100:] == regions[3].theta)
    with pytest.raises(InvalidInputError, match="no region 12"):
        entry_profile(12)


def test_the_entry_error_sums_the_samples_where_the_region_is_active() -> None:
    run = SimpleNamespace(
        y=np.array([[1e3, 0.1], [2e3, 0.3], [0.0, 0.0]]),
        reference=np.zeros((3, 2)),
        region_index=np.array([4, 5, 4]),
    )
    assert entry_errors(run, 4) == pytest.approx([1.0, 0.01])
    assert entry_errors(run, 5) == pytest.approx([4.0, 0.09])


def test_nervous_weights_that_bang_the_valves_at_each_entry_are_repaired() -> None:
    # Weights that chatter on the engine stand-in enter region 0 far worse than the default
    # weights; the repair keeps the cheapest setting (true cost there) that enters at least
    # as well as the default weights, and its record is what the entries measure.
    region = default_regions().regions[0]
    true = FeatureCost(cost=CALIBRATORS["balanced"].true_badness, plant=HIFI)

    def region_cost(ws: Any) -> np.ndarray:
        return np.asarray(true(region, list(ws)))

    weights, record = repair_entry(0, {0: NERVOUS}, plant=HIFI, region_cost=region_cost, n=4)
    assert record.egr_before > record.egr_default and record.repaired
    assert record.evaluations == 4 + len(ENTRY_POWERS) + 1
    assert record.egr_after <= record.egr_default
    entries = cycle_run({0: weights} | {i: Weights.default() for i in range(1, 12)},
                        plant=HIFI, profile=entry_profile(0))  # fmt: skip
    assert entry_errors(entries, 0)[1] == pytest.approx(record.egr_after)
    assert record.cost_after == pytest.approx(float(region_cost([weights])[0]))
    assert record.cost_after <= float(region_cost([Weights.default()])[0])


def _fake_entries(seen: list[Weights]) -> Any:
    """A cycle whose EGR-rate error in region 0's samples is 0.1·sqrt(3 / tr R) of its
    weights (0.1 with the default weights), boost error 1 kPa; records region 0's weights."""

    def run(weights: Any, **_: Any) -> Any:
        seen.append(weights[0])
        err = 0.1 * math.sqrt(3.0 / np.trace(weights[0].R))
        return SimpleNamespace(
            y=np.array([[1e3, err], [1e3, 0.0]]),
            reference=np.zeros((2, 2)),
            region_index=np.array([0, 1]),
        )

    return run


def test_the_repair_keeps_the_cheapest_setting_that_enters_as_well_as_the_default(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Entering well needs tr R ≥ 3 (the default's); the cost grows with tr R and with the
    # terminal weight's distance from the tuned one (the default's is half of it): the
    # setting kept is the cheapest of those tried that enter well, the default weights
    # included, and here a knob setting beats them (whatever share of the gain it keeps).
    seen: list[Weights] = []
    monkeypatch.setattr("mpctune.sim.cycle_run", _fake_entries(seen))
    tuned = Weights(2.0 * np.eye(4), np.eye(4), 0.5 * np.eye(3))

    def cost(w: Weights) -> float:
        return float(np.trace(w.R) + 5.0 * abs(math.log(np.trace(w.P) / 8.0)))

    def region_cost(ws: Any) -> np.ndarray:
        return np.array([cost(w) for w in ws])

    weights, record = repair_entry(
        0, {0: tuned}, plant=HIFI, region_cost=region_cost, n=16, min_kept=0.0
    )
    trials = seen[2:]  # after the tuned and the default weights
    assert len(trials) == 16 + len(ENTRY_POWERS) and record.evaluations == len(trials) + 1
    assert trials[16:] == [toward_default(tuned, s) for s in ENTRY_POWERS]
    for w in trials[:16]:  # knob settings: every weight within the factor of the tuned one
        ratio = np.diag(w.R) / np.diag(tuned.R)
        assert np.all(ratio <= ENTRY_FACTOR * (1 + 1e-9)) and np.all(ratio >= 1 / ENTRY_FACTOR)
    good = [w for w in [*trials, Weights.default()] if np.trace(w.R) >= 3.0 - 1e-12]
    best = min(good, key=cost)
    assert weights == best and best != Weights.default() and cost(best) < cost(Weights.default())
    assert record.cost_after == pytest.approx(cost(best)) and record.cost_before == cost(tuned)
    assert record.egr_after <= record.egr_default == pytest.approx(0.01)

    seen.clear()  # weights that enter well already: nothing is tried, nothing changes
    calm = Weights(np.eye(4), np.eye(4), 2.0 * np.eye(3))
    kept, record = repair_entry(0, {0: calm}, plant=HIFI, region_cost=region_cost, n=16)
    assert kept is calm and not record.repaired and record.evaluations == 0 and len(seen) == 2
    seen.clear()  # only the default weights enter well, and they give up the whole gain
    jumpy = Weights(2.0 * np.eye(4), np.eye(4), 0.001 * np.eye(3))
    kept, record = repair_entry(0, {0: jumpy}, plant=HIFI, region_cost=region_cost, n=8)
    assert kept is jumpy and not record.repaired and record.evaluations == 8 + 2 + 1
    assert record.egr_after == record.egr_before > record.egr_default
    assert repair_entry(0, {0: jumpy}, plant=HIFI, region_cost=region_cost, n=8,
                        min_kept=0.0)[0] == Weights.default()  # fmt: skip
    with pytest.raises(InvalidInputError, match="min_kept"):
        repair_entry(0, {0: calm}, plant=HIFI, region_cost=region_cost, min_kept=1.5)
    with pytest.raises(InvalidInputError, match="need n ≥ 1"):
        repair_entry(0, {0: calm}, plant=HIFI, region_cost=region_cost, n=0)


def test_a_set_is_repaired_region_by_region_against_the_set_as_given(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The fake entries: only region 0's weights matter, so region 4 enters well and stays;
    # region 0 is searched with the polish objective (the pair's step responses) as its cost.
    from mpctune.plant.plantset import PlantSet
    from mpctune.tuning import repair_entries

    seen: list[Weights] = []
    monkeypatch.setattr("mpctune.sim.cycle_run", _fake_entries(seen))
    pair = PlantSet((NAMED_PLANTS["airpath4"], HIFI), name="pair", guard=True)
    objective = FeatureCost(cost=CALIBRATORS["balanced"].true_badness, plants=pair)
    regions = [default_regions().regions[i] for i in (0, 4)]
    tuned = {0: Weights(np.eye(4), np.eye(4), 0.5 * np.eye(3)), 4: Weights.default()}
    weights, records = repair_entries(regions, objective, tuned, target=HIFI, n=4)
    assert [r.region_index for r in records] == [0, 4]
    assert weights[4] is tuned[4] and not records[1].repaired and records[1].evaluations == 0
    assert records[0].evaluations == 4 + 2 + 1
    assert (weights[0] != tuned[0]) == records[0].repaired
    if records[0].repaired:
        assert np.trace(weights[0].R) >= 3.0 - 1e-12  # enters as well as the default
