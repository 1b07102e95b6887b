"""Closed-loop step responses on the plant's 12 regions."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.features import response_features
from mpctune.mpc import StateBounds, Weights, spec_state_bounds
from mpctune.plant import INPUT_LOWER, INPUT_UPPER, RegionSet, default_regions
from mpctune.sim import START_OFFSET, StepResponse, step_response, step_responses

FAST = Weights(np.eye(4), np.eye(4), 0.05 * np.eye(3))

# Near-singular R (eigenvalues 1.8e-8 … 6.7e-7) with ill-conditioned P, Q: a false
# equilibrium with throttle and EGR valve pinned in region 3 (found by a random scan).
STALLING = Weights.from_vector(
    [
        95.556785461172041, 117.42607998625974, 86.356757628953318, 79.16240604247723,
        364.60619367521764, 222.1208491000321, 129.17687975538362, 139.32197984686678,
        89.673342601906029, 80.424881511278571, 19.140965025881322, -10.570687431712384,
        1.3577671970897347, 35.111995303744436, 5.9485575354229399, -0.67954327435283779,
        -19.37782752275163, 0.15867996674050325, 2.4858481737805747, 64.746975553863351,
        5.9907744793722707e-07, -1.8465250043476316e-07, 1.3752602553338801e-08,
        1.2639313626858327e-07, -1.2753131780560543e-07, 3.2245768775250313e-07,
    ]
)  # fmt: skip


@pytest.fixture(scope="module")
def regions() -> RegionSet:
    return default_regions()


def _settling(resp: StepResponse) -> float:
    f = response_features(resp)
    assert f.failure is None, f.failure.flags
    return max(f["y1_settling_time"], f["y2_settling_time"])


def test_scenario_shape_and_normalisation(regions: RegionSet) -> None:
    r = regions[5]
    resp = step_response(r, Weights.default())
    assert resp.t.shape == (251,) and resp.y.shape == (251, 2) and resp.u.shape == (251, 3)
    assert_allclose(resp.t[[0, -1]], [0.0, 5.0], rtol=0, atol=1e-12)
    # starts at the steady state for r + (+10 kPa, -0.03)
    assert_allclose(resp.y0, r.reference + START_OFFSET, rtol=1e-6)
    assert_allclose(resp.y_norm[0], [0.0, 0.0], atol=1e-12)
    assert_allclose(resp.y_norm, (resp.y - resp.y0) / (r.reference - resp.y0), rtol=1e-12)
    assert resp.region_index == 5 and resp.plant == "airpath4"


def test_default_tuning_settles_every_region_as_the_spec_says(regions: RegionSet) -> None:
    times = [_settling(step_response(r, Weights.default())) for r in regions]
    assert max(times) < 5.0
    assert sum(t < 3.0 for t in times) >= 8


def test_a_faster_stable_tuning_settles_every_region_within_3_s(regions: RegionSet) -> None:
    for r in regions:
        resp = step_response(r, FAST)
        assert _settling(resp) < 3.0
        assert_allclose(resp.y_norm[-1], [1.0, 1.0], atol=5e-3)  # bounded steady-state error


def test_input_bounds_hold_and_the_box_path_is_used(regions: RegionSet) -> None:
    resp = step_response(regions[1], Weights(np.eye(4), np.eye(4), 1e-4 * np.eye(3)))
    assert resp.stats.n_box > 0
    assert np.all(resp.u >= INPUT_LOWER) and np.all(resp.u <= INPUT_UPPER)
    assert np.any(np.isclose(resp.u, INPUT_LOWER) | np.isclose(resp.u, INPUT_UPPER))


def test_a_binding_state_bound_limits_the_egr_undershoot(regions: RegionSet) -> None:
    r = regions[0]
    free = step_response(r, Weights.default())
    lower = spec_state_bounds().lower.copy()
    lower[3] = free.y0[1] - 0.002  # F_egr may dip at most 0.002 below its start
    bounded = step_response(
        r, Weights.default(), state_bounds=StateBounds(lower, spec_state_bounds().upper)
    )
    violation_free = lower[3] - free.y[:, 1].min()
    violation_bounded = lower[3] - bounded.y[:, 1].min()
    assert violation_free > 0.005  # without the bound F_egr dips well below it
    assert bounded.stats.n_state_qp > 0 and bounded.stats.n_failed == 0
    # soft bound on the linear model; the nonlinear plant still dips a little below it
    assert violation_bounded < 0.25 * violation_free


def test_compiled_loop_equals_the_python_loop(regions: RegionSet) -> None:
    w = Weights(np.eye(4), np.eye(4), 1e-3 * np.eye(3))
    fast = step_response(regions[4], w)
    slow = step_response(regions[4], w, compiled=False)
    assert fast.stats.n_box > 0
    assert_allclose(fast.u, slow.u, rtol=0, atol=1e-8)
    assert_allclose(fast.y, slow.y, rtol=1e-12)


def test_osqp_solver_matches_the_exact_fast_path(regions: RegionSet) -> None:
    fast = step_response(regions[4], FAST)
    osqp = step_response(regions[4], FAST, solver="osqp")
    assert osqp.stats.n_osqp == 251
    assert_allclose(fast.y_norm, osqp.y_norm, rtol=0, atol=1e-5)


def test_near_singular_r_oscillates_and_is_flagged(regions: RegionSet) -> None:
    w = Weights(np.diag([1.0, 0, 0, 1]), np.diag([1.0, 0, 0, 1]), 1e-8 * np.eye(3))
    f = response_features(step_response(regions[0], w))
    assert f.failure is not None
    assert "y1:oscillating" in f.failure.flags
    assert f["y1_settling_time"] > 5.0  # scored as not settled


def test_near_singular_r_stalls_with_actuators_pinned_and_is_flagged(regions: RegionSet) -> None:
    f = response_features(step_response(regions[3], STALLING))
    assert f.failure is not None
    assert "y1:stalled" in f.failure.flags
    assert "u_thr" in f.failure.pinned_inputs


def test_step_responses_are_deterministic(regions: RegionSet) -> None:
    # n_jobs=2 stays in process at this size (MIN_PER_WORKER); the cross-process case is
    # tests/sim/test_sim_workers.py.
    ws = [Weights(np.eye(4), np.eye(4), s * np.eye(3)) for s in np.geomspace(0.01, 3.0, 64)]
    serial = step_responses(regions[2], ws)
    parallel = step_responses(regions[2], ws, n_jobs=2)
    for a, b in zip(serial, parallel, strict=True):
        assert np.array_equal(a.y, b.y) and np.array_equal(a.u, b.u)
    again = step_response(regions[2], ws[0])
    assert np.array_equal(again.y, serial[0].y)


def test_step_responses_pair_regions_and_weights(regions: RegionSet) -> None:
    out = step_responses([regions[0], regions[11]], [FAST, Weights.default()])
    assert [r.region_index for r in out] == [0, 11]
    with pytest.raises(InvalidInputError):
        step_responses([regions[0]], [FAST, FAST])
    with pytest.raises(InvalidInputError):
        step_response(regions[0], FAST, plant="diesel")


def test_higher_fidelity_plant_tracks_under_the_default_tuning(regions: RegionSet) -> None:
    resp = step_response(regions[5], Weights.default(), plant="wahlstrom")
    assert resp.plant == "wahlstrom"
    assert_allclose(resp.y_norm[0], [0.0, 0.0], atol=1e-9)
    assert_allclose(resp.y_norm[-1], [1.0, 1.0], atol=0.1)  # offset from model mismatch
