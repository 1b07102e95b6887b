"""Tuning on the closed loop with a simulated calibrator's true cost (small budgets)."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.expert import CALIBRATORS
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.tuning import (
    DEFAULT,
    FeatureCost,
    RegionTuning,
    assemble_region,
    plan_region,
    run_restart,
    tune_region,
    tune_regions,
)

# A budget of ~40 closed-loop runs per region: enough to beat the default tuning.
SMALL = DEFAULT.with_overrides(n_initial=8, n_restarts=1, iterations=6, directions=2)
CALIBRATOR = CALIBRATORS["balanced"]


@pytest.fixture(scope="module")
def objective() -> FeatureCost:
    return FeatureCost(cost=CALIBRATOR.true_badness, name=CALIBRATOR.name)


@pytest.fixture(scope="module")
def regions() -> tuple:  # type: ignore[type-arg]
    return tuple(default_regions().regions)


@pytest.fixture(scope="module")
def tuned_all(regions: tuple, objective: FeatureCost) -> list[RegionTuning]:  # type: ignore[type-arg]
    return [tune_region(r, objective, preset=SMALL, seed=11) for r in regions]


def test_tuning_improves_every_region_over_the_default(
    tuned_all: list[RegionTuning],
    objective: FeatureCost,
    regions: tuple,  # type: ignore[type-arg]
) -> None:
    assert len(tuned_all) == 12
    for result, region in zip(tuned_all, regions, strict=True):
        assert result.cost < result.default_cost, result.region_index
        # The reported costs are what the objective says about the reported weights.
        again = objective(region, [result.weights, Weights.default()])
        np.testing.assert_allclose(again, [result.cost, result.default_cost], rtol=1e-9)


def test_results_record_budget_preset_seed_and_provenance(
    tuned_all: list[RegionTuning],
) -> None:
    for result in tuned_all:
        assert result.evaluations == SMALL.evaluations
        assert result.preset == SMALL and result.seed == 11
        assert result.provenance.kind == "given"
        assert result.provenance.name == CALIBRATOR.name
        assert result.provenance.plant == "airpath4"
        summary = result.to_dict()
        assert summary["score_tuned"] == result.cost
        assert min(summary["eigenvalues"]["R"]) >= SMALL.d


def test_same_seed_same_result_other_seed_other_result(
    regions: tuple,
    objective: FeatureCost,
    tuned_all: list[RegionTuning],  # type: ignore[type-arg]
) -> None:
    again = tune_region(regions[4], objective, preset=SMALL, seed=11)
    assert again == tuned_all[4]
    other = tune_region(regions[4], objective, preset=SMALL, seed=12)
    assert other.weights != again.weights


def test_fan_out_steps_reproduce_tune_region(
    regions: tuple,
    objective: FeatureCost,
    tuned_all: list[RegionTuning],  # type: ignore[type-arg]
) -> None:
    region = regions[7]
    preset = SMALL
    plan = plan_region(region, objective, preset=preset, seed=11)
    # Restarts are independent: run them in reverse order, as separate steps would.
    restarts = [run_restart(region, objective, plan, k) for k in reversed(range(len(plan.starts)))]
    assert assemble_region(region, plan, restarts, objective.provenance) == tuned_all[7]


@pytest.mark.slow
def test_parallel_regions_match_serial_and_report_progress(
    regions: tuple,
    objective: FeatureCost,
    tuned_all: list[RegionTuning],  # type: ignore[type-arg]
) -> None:
    events: list[tuple[int, int, float]] = []
    subset = [regions[0], regions[5], regions[11]]
    run = tune_regions(
        subset,
        objective,
        preset=SMALL,
        seed=11,
        n_workers=2,
        progress=lambda r, i, c: events.append((r, i, c)),
    )
    assert [r.region_index for r in run.regions] == [0, 5, 11]
    for got, want in zip(run.regions, [tuned_all[0], tuned_all[5], tuned_all[11]], strict=True):
        assert got == want
    assert run.evaluations == 3 * SMALL.evaluations
    for region_index in (0, 5, 11):
        mine = [(i, c) for r, i, c in events if r == region_index]
        assert {i for i, _ in mine} == set(range(SMALL.iterations + 1))
        best = [c for _, c in sorted(mine)]
        assert best == sorted(best, reverse=True)  # best cost so far never rises
