"""The polish on the engine stand-in: its search, its objective, and the drive-cycle guard."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import pytest

from mpctune.errors import InvalidInputError
from mpctune.expert import CALIBRATORS
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.plant.plantset import NAMED_PLANTS, PlantSet, plant_set
from mpctune.sim import cycle_run
from mpctune.tuning import (
    Candidate,
    CycleCheck,
    FeatureCost,
    Polish,
    PolishRound,
    cycle_fallback,
    cycle_guard,
    polish_region,
    polish_set,
    target_plant,
    toward_default,
)
from mpctune.tuning.knobs import TrustRegion, apply_knobs, calmer
from mpctune.tuning.objectives import WORST_BADNESS

CAL = CALIBRATORS["balanced"]
HIFI = NAMED_PLANTS["wahlstrom"]
PAIR = PlantSet((NAMED_PLANTS["airpath4"], HIFI), name="pair", guard=True)
NERVOUS = Weights(np.eye(4), 10.0 * np.eye(4), 0.01 * np.eye(3))


@pytest.fixture(scope="module")
def region() -> Any:
    return default_regions().regions[6]


@pytest.fixture(scope="module")
def objective() -> FeatureCost:
    return FeatureCost(cost=CAL.true_badness, plants=PAIR)


def test_the_target_is_the_sets_higher_fidelity_plant() -> None:
    assert target_plant(plant_set("robust")) == HIFI
    assert target_plant(plant_set("design")) is None
    assert target_plant(None) is None
    lagged = plant_set({"plants": ["airpath4", "airpath4-lag"]})
    assert target_plant(lagged) is None


def _polish_cost(objective: FeatureCost, region: Any, w: Weights) -> float:
    """The polish objective written out: the target's cost plus every plant's excess over
    the default weights (failures at least the failure cost)."""
    per_plant = [objective.costs_on(p, region, [w])[0] for p in PAIR.plants]
    default = [objective.costs_on(p, region, [Weights.default()])[0] for p in PAIR.plants]
    excess = sum(max(0.0, c - d) for c, d in zip(per_plant, default, strict=True))
    return float(per_plant[1] + excess)


def test_a_polish_keeps_only_settings_in_the_box_that_beat_the_tuned_weights(
    region: Any, objective: FeatureCost
) -> None:
    tuned = Weights.default()
    polish = polish_region(region, objective, tuned, target=HIFI, n=8, keep=3, seed=4)
    assert polish.evaluations == 1 + 8 + 4
    assert polish.cost_before == pytest.approx(_polish_cost(objective, region, tuned))
    assert polish.moved and 1 <= len(polish.candidates) <= 3
    costs = [c.cost for c in polish.candidates]
    assert costs == sorted(costs) and costs[0] < polish.cost_before
    assert polish.gain == pytest.approx(polish.cost_before - costs[0])
    box = TrustRegion(3.0)
    for c in polish.candidates:
        assert box.contains(c.knobs)
        assert c.weights == apply_knobs(tuned, c.knobs)
        assert c.cost == pytest.approx(_polish_cost(objective, region, c.weights))
    again = polish_region(region, objective, tuned, target=HIFI, n=8, keep=3, seed=4)
    assert [c.knobs for c in again.candidates] == [c.knobs for c in polish.candidates]
    record = polish.to_dict()
    assert record["region"] == 6 and len(record["candidates"]) == len(polish.candidates)
    # Its JSON form (what a tune job's tasks pass on) rebuilds it exactly.
    assert Polish.from_json(json.loads(json.dumps(polish.to_json()))) == polish
    checks = (CycleCheck(6, 0, 1.01, 0.99, False), CycleCheck(6, 1, 1.0, 0.97, True))
    polish_round = PolishRound((polish,), checks)
    assert PolishRound.from_json(json.loads(json.dumps(polish_round.to_json()))) == polish_round


def test_a_setting_that_fails_on_any_plant_is_never_a_candidate(
    region: Any, objective: FeatureCost
) -> None:
    # From weights that chatter on the engine stand-in, the tuned weights score the failure
    # cost; whatever the polish keeps scores below it, so it fails on no plant.
    polish = polish_region(region, objective, NERVOUS, target=HIFI, n=8, seed=1)
    assert polish.cost_before >= WORST_BADNESS
    for c in polish.candidates:
        assert c.cost < WORST_BADNESS
        for p in PAIR.plants:
            features = objective.features(region, [c.weights], plant=p)[0]
            assert features is not None
            assert features.failure is None or not features.failure.unacceptable


def test_a_polish_refuses_a_target_outside_the_set_and_tiny_budgets(
    region: Any, objective: FeatureCost
) -> None:
    lag = NAMED_PLANTS["airpath4-lag"]
    with pytest.raises(InvalidInputError, match="not in the plant set"):
        polish_region(region, objective, Weights.default(), target=lag, n=4)
    with pytest.raises(InvalidInputError, match="n ≥ 2"):
        polish_region(region, objective, Weights.default(), target=HIFI, n=1)
    with pytest.raises(InvalidInputError, match="cycle tolerance"):
        cycle_guard({}, [], plant=HIFI, tolerance=-0.1)


def _polish_of(index: int, tuned: Weights, *candidates: Weights) -> Polish:
    return Polish(
        region_index=index,
        tuned=tuned,
        cost_before=10.0,
        candidates=tuple(
            Candidate((0.0,) * 8, w, 10.0 - 1.0 - k) for k, w in enumerate(candidates)
        ),
        evaluations=1 + len(candidates),
    )


@pytest.mark.slow
def test_the_cycle_guard_refuses_a_polish_that_chatters_in_the_cycle_and_takes_the_next() -> None:
    # Region 0 holds most of the EUDC; weights that chatter on the engine stand-in ruin its
    # EGR-rate tracking there, so the guard refuses them and tries the region's next
    # candidate (the tuned weights scaled by 1: the same cycle), which passes.
    tuned = {i: Weights.default() for i in range(12)}
    same = apply_knobs(tuned[0], np.zeros(8))
    polish = _polish_of(0, tuned[0], NERVOUS, same)
    kept, checks = cycle_guard(tuned, [polish], plant=HIFI)
    assert [(c.region_index, c.candidate, c.kept) for c in checks] == [(0, 0, False), (0, 1, True)]
    assert checks[0].egr_ratio > 1.05
    assert checks[1].boost_ratio == pytest.approx(1.0) and checks[1].egr_ratio == pytest.approx(1.0)
    assert kept[0] is same and all(kept[i] is tuned[i] for i in range(1, 12))
    nervous = cycle_run({**tuned, 0: NERVOUS}, plant=HIFI).tracking
    default = cycle_run(tuned, plant=HIFI).tracking
    assert checks[0].egr_ratio == pytest.approx(nervous.egr_rms / default.egr_rms)
    assert math.isfinite(checks[0].boost_ratio)


def test_the_cycle_guard_gives_the_same_result_whatever_its_width(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # With the fake cycle, R = s·I in a region scales its EGR-rate error by 1/sqrt(s): a
    # candidate with s < 1 tracks worse than the default weights and is refused, s > 1 passes.
    monkeypatch.setattr("mpctune.sim.cycle_run", _fake_cycle)
    tuned = {i: Weights.default() for i in range(12)}

    def scaled(*s: float) -> list[Weights]:
        return [Weights(np.eye(4), np.eye(4), x * np.eye(3)) for x in s]

    polishes = [
        _polish_of(1, tuned[1], *scaled(0.5, 0.6, 2.0, 0.7)),  # the third passes
        _polish_of(4, tuned[4], *scaled(0.5, 0.5, 0.5, 0.5)),  # none does
        _polish_of(7, tuned[7], *scaled(3.0)),  # the first does
    ]
    outcomes, calls = {}, {}
    for width in (1, 2, 3, 4):
        sizes: list[int] = []

        def recording_map(f: Any, *columns: Any, sizes: list[int] = sizes) -> Any:
            sizes.append(len(columns[0]))
            return map(f, *columns)

        weights, checks = cycle_guard(
            tuned, polishes, plant=HIFI, map_cycles=recording_map, width=width
        )
        outcomes[width], calls[width] = (weights, checks), sizes
    assert all(outcomes[w] == outcomes[1] for w in (2, 3, 4))
    weights, checks = outcomes[1]
    tried = [(c.region_index, c.candidate, c.kept) for c in checks]
    assert tried[:3] == [(1, 0, False), (1, 1, False), (1, 2, True)]
    assert weights[1] == polishes[0].candidates[2].weights and weights[7] is not tuned[7]
    assert calls[1] == [1] * len(calls[1]) and max(calls[2]) == 2
    assert calls[4][0] == 4  # region 1's four candidates at once; the fourth's is not kept
    with pytest.raises(InvalidInputError, match="width"):
        cycle_guard(tuned, polishes, plant=HIFI, width=0)


def test_a_set_with_nothing_to_polish_runs_no_cycle() -> None:
    tuned = {3: Weights.default()}
    unmoved = Polish(3, tuned[3], 1.0, (), 9)
    assert cycle_guard(tuned, [unmoved], plant=HIFI) == (tuned, [])


@pytest.mark.slow
def test_each_round_polishes_about_the_last_ones_result(objective: FeatureCost) -> None:
    region = default_regions().regions[9]
    polished = polish_set([region], objective, {9: Weights.default()}, target=HIFI, n=4, rounds=2)
    first, second = polished.rounds
    assert first.polishes[0].tuned == Weights.default()
    after_first = (
        first.polishes[0].candidates[first.checks[-1].candidate].weights
        if first.kept
        else Weights.default()
    )
    assert second.polishes[0].tuned == after_first
    assert polished.kept == sorted(set(first.kept) | set(second.kept))
    record = polished.to_dict(HIFI)
    assert [r["kept"] for r in record["rounds"]] == [first.kept, second.kept]
    with pytest.raises(InvalidInputError, match="at least one round"):
        polish_set([region], objective, {9: Weights.default()}, target=HIFI, rounds=0)


def test_toward_default_walks_the_log_euclidean_geodesic_to_the_default() -> None:
    w = Weights(np.diag([4.0, 1.0, 0.0, 9.0]), 0.25 * np.eye(4), np.diag([0.01, 1.0, 100.0]))
    assert toward_default(w, 1.0) == w
    assert toward_default(w, 0.0) == Weights.default()
    half = toward_default(w, 0.5)
    np.testing.assert_allclose(np.diag(half.P), [2.0, 1.0, 0.0, 3.0], atol=1e-12)
    np.testing.assert_allclose(np.diag(half.R), [0.1, 1.0, 10.0])
    # A rotated (non-diagonal) weight: W^a then ^b is W^(ab), and eigenvectors are kept.
    rng = np.random.default_rng(3)
    m = rng.normal(size=(4, 4))
    rotated = Weights(m @ m.T, np.eye(4), np.eye(3))
    np.testing.assert_allclose(
        toward_default(toward_default(rotated, 0.5), 0.5).P,
        toward_default(rotated, 0.25).P,
        atol=1e-9,
    )
    np.testing.assert_allclose(
        toward_default(rotated, 0.5).P @ toward_default(rotated, 0.5).P, rotated.P, atol=1e-9
    )
    with pytest.raises(InvalidInputError, match="0 ≤ s ≤ 1"):
        toward_default(w, 1.5)


@pytest.mark.slow
def test_the_fallback_moves_the_region_that_ruins_the_cycle_back_until_it_tracks() -> None:
    # Weights that chatter on the engine stand-in in region 0 (where the EUDC idles) put the
    # set's EGR-rate error far above the default weights'; the fallback takes region 0 (the
    # only one with excess error) toward the default until the cycle tracks at least as well
    # as the default.
    tuned = {i: Weights.default() for i in range(12)} | {0: NERVOUS}
    default = cycle_run({i: Weights.default() for i in range(12)}, plant=HIFI).tracking
    before = cycle_run(tuned, plant=HIFI).tracking
    assert before.egr_rms > 1.05 * default.egr_rms
    true = FeatureCost(cost=CAL.true_badness, plant=HIFI)
    regions = default_regions().regions

    def region_cost(index: int, w: Weights) -> float:
        return float(true(regions[index], [w])[0])

    weights, checks = cycle_fallback(tuned, plant=HIFI, region_cost=region_cost)
    # Region 0 first, one rung on each ladder (the default's calm ladder starts at R·1.5).
    assert [(c.region_index, c.power, c.calm) for c in checks[:2]] == [(0, 0.5, 1.0), (0, 1.0, 1.5)]
    kept = [c for c in checks if c.kept]
    assert kept and kept[-1].egr_ratio <= 1.0
    moved = {c.region_index for c in kept}
    assert all(weights[i] is tuned[i] for i in range(12) if i not in moved)
    last = {c.region_index: (c.power, c.calm) for c in kept}
    for i, (s, c) in last.items():
        calmed = apply_knobs(tuned[i], calmer(c)) if c != 1.0 else tuned[i]
        assert weights[i] == (toward_default(calmed, s) if s != 1.0 else calmed)
    after = cycle_run(weights, plant=HIFI).tracking
    assert after.egr_rms <= default.egr_rms
    assert kept[-1].egr_ratio == pytest.approx(after.egr_rms / default.egr_rms)
    assert kept[-1].boost_ratio == pytest.approx(after.boost_rms_kpa / default.boost_rms_kpa)


def _fake_cycle(weights: Any, **_: Any) -> Any:
    """A drive cycle of 10 samples per region whose EGR-rate error in a region's samples is
    0.1·sqrt(3 / tr R) of its weights (0.1 with the default weights), boost error 1."""
    from types import SimpleNamespace

    err = np.repeat([0.1 * math.sqrt(3.0 / np.trace(weights[i].R)) for i in range(12)], 10)
    y = np.column_stack([np.zeros(120), err])
    return SimpleNamespace(
        y=y,
        reference=np.zeros((120, 2)),
        region_index=np.repeat(np.arange(12), 10),
        tracking=SimpleNamespace(boost_rms_kpa=1.0, egr_rms=float(np.sqrt(np.mean(err**2)))),
    )


def test_the_fallback_gives_up_the_cheapest_gains_first(monkeypatch: pytest.MonkeyPatch) -> None:
    # Two regions carry the same excess cycle error and the same step-response gain, lost
    # linearly in tr R in region 2 and quadratically in region 5 (little at first, most at
    # the end): each step takes the move with the most error removed per share of gain lost
    # (the powers alone: no calm ladder).
    monkeypatch.setattr("mpctune.sim.cycle_run", _fake_cycle)
    calm = Weights(np.eye(4), np.eye(4), 0.01 * np.eye(3))
    tuned = {i: Weights.default() for i in range(12)} | {2: calm, 5: calm}
    cost = {2: lambda w: np.trace(w.R), 5: lambda w: 10.0 * (np.trace(w.R) - 0.03) ** 2}

    def region_cost(index: int, w: Weights) -> float:
        return float(cost.get(index, lambda w: 1.0)(w))

    weights, checks = cycle_fallback(tuned, plant=HIFI, region_cost=region_cost, calm=())
    kept = [(c.region_index, c.power) for c in checks if c.kept]
    assert kept == [(5, 0.5), (2, 0.5), (5, 0.25), (2, 0.25), (2, 0.0), (5, 0.0)]
    assert weights[2] == weights[5] == Weights.default()
    assert all(weights[i] is tuned[i] for i in range(12) if i not in (2, 5))
    assert checks[-1].egr_ratio == pytest.approx(1.0)
    # Only the regions with excess error are tried: both at each step until region 2 is done.
    assert {c.region_index for c in checks} == {2, 5} and len(checks) == 5 * 2 + 1


def test_the_fallback_calms_the_actuators_before_it_gives_up_tracking(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # The step-response cost depends on Q alone, least at the tuned Q (calming the
    # actuators loses nothing), so the calm ladder beats the powers: R·2, then R·4 (the
    # default's tr R, so the fake cycle's default error), and the fallback stops with the
    # region's tracking weights intact.  All trials of a step go to one map call.
    monkeypatch.setattr("mpctune.sim.cycle_run", _fake_cycle)
    nervous = Weights(np.eye(4), 5.0 * np.eye(4), 0.25 * np.eye(3))
    tuned = {i: Weights.default() for i in range(12)} | {2: nervous}
    calls: list[int] = []

    def recording_map(f: Any, *columns: Any) -> Any:
        calls.append(len(columns[0]))
        return map(f, *columns)

    def region_cost(index: int, w: Weights) -> float:
        return float((np.trace(w.Q) - 20.0) ** 2 if index == 2 else 1.0)

    weights, checks = cycle_fallback(
        tuned, plant=HIFI, region_cost=region_cost, calm=(2.0, 4.0), map_cycles=recording_map
    )
    kept = [(c.region_index, c.power, c.calm) for c in checks if c.kept]
    assert kept == [(2, 1.0, 2.0), (2, 1.0, 4.0)]
    np.testing.assert_allclose(weights[2].Q, nervous.Q)
    np.testing.assert_allclose(weights[2].R, np.eye(3))
    assert checks[-1].egr_ratio == pytest.approx(1.0)
    # The default and the set, then each step's two trials (the next power, the next calm).
    assert calls == [2, 2, 2]
    assert [(c.power, c.calm) for c in checks] == [(0.5, 1.0), (1.0, 2.0), (0.5, 2.0), (1.0, 4.0)]
    with pytest.raises(InvalidInputError, match="calm factors must"):
        cycle_fallback(tuned, plant=HIFI, region_cost=region_cost, calm=(4.0, 2.0))


def test_the_fallback_values_no_error_removed_beyond_the_default_weights(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Region 5 already tracks better than the default weights, so region 2 (error 0.2 in its
    # samples) need not come all the way down.  R·4 would take it to the default's error,
    # past the target, for 50 % of its gain; W^½ comes close to the target for 40 %.  In
    # units of the default's squared error the set is 0.194 above it, R·4 removes 0.25 and
    # W^½ 0.167: counted in full the larger removal would win (0.25/0.55 against
    # 0.167/0.45), capped at what the target needs (0.194/0.55) it does not.
    monkeypatch.setattr("mpctune.sim.cycle_run", _fake_cycle)
    tuned = {i: Weights.default() for i in range(12)} | {
        2: Weights(np.eye(4), 4.0 * np.eye(4), 0.25 * np.eye(3)),
        5: Weights(np.eye(4), np.eye(4), 3.0 * np.eye(3)),
    }

    def region_cost(index: int, w: Weights) -> float:
        if index != 2:
            return 1.0
        calm = np.interp(np.trace(w.R), [0.75, 1.5, 3.0], [0.0, 1.6, 12.0])
        return float(calm + abs(np.trace(w.Q) - 16.0))

    weights, checks = cycle_fallback(
        tuned, plant=HIFI, region_cost=region_cost, powers=(0.5, 0.0), calm=(4.0,)
    )
    assert [(c.power, c.calm) for c in checks[:2]] == [(0.5, 1.0), (1.0, 4.0)]
    assert checks[0].kept and not checks[1].kept
    assert weights[5] is tuned[5]


def test_the_fallback_leaves_a_set_that_tracks_as_well_as_the_default_alone() -> None:
    tuned = {4: Weights.default()}
    weights, checks = cycle_fallback(tuned, plant=HIFI, region_cost=lambda i, w: 0.0)
    assert weights == tuned and checks == []
    for bad in ((0.0, 0.5), (1.0,)):
        with pytest.raises(InvalidInputError, match="powers must decrease"):
            cycle_fallback(tuned, plant=HIFI, region_cost=lambda i, w: 0.0, powers=bad)
