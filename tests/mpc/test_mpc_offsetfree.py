"""Offset-free MPC: zero steady-state error under constant mismatch; unchanged when off."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.mpc import SCALING, OffsetFree, RegionController, SwitchedMPC, Weights
from mpctune.mpc.offsetfree import offset_free_design
from mpctune.plant import INPUT_LOWER, INPUT_UPPER

from .conftest import LtiRegion, make_lti_region

N = 2000  # 40 s: the disturbance estimate converges geometrically


def mismatched_loop(
    region: LtiRegion, ctrl: RegionController, *, gain_error: float, bias: np.ndarray
) -> np.ndarray:
    """Closed loop on a plant whose B is off by ``gain_error`` with a constant state bias."""
    A, B = region.model.A, region.model.B * (1.0 + gain_error)
    x = region.x_ss + np.array([8.0e3, 5.0e3, 0.01, -0.02])
    xs = np.zeros((N + 1, 4))
    xs[0] = x
    for k in range(N):
        u = ctrl.make_step(xs[k])
        xs[k + 1] = region.x_ss + A @ (xs[k] - region.x_ss) + B @ (u - region.u_ss) + bias
    return xs


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_zero_steady_state_error_under_constant_mismatch(seed: int) -> None:
    region = make_lti_region(np.random.default_rng(seed))
    bias = np.array([150.0, -100.0, 0.0002, 0.0002])  # physical units per sample
    paper = RegionController(region, Weights.default()).setup()
    free = RegionController(region, Weights.default(), offset_free=OffsetFree()).setup()
    off = mismatched_loop(region, paper, gain_error=0.25, bias=bias)
    on = mismatched_loop(region, free, gain_error=0.25, bias=bias)
    ref = region.x_ss[[0, 3]]
    scale = SCALING.state[[0, 3]]
    err_off = np.abs(off[-1, [0, 3]] - ref) / scale
    err_on = np.abs(on[-1, [0, 3]] - ref) / scale
    assert np.max(err_off) > 0.01  # the paper's controller keeps an offset (scaled units)
    assert np.max(err_on) < 1e-6  # offset-free: none left
    assert np.max(np.abs(on[-50:] - on[-1])) < 1e-3 * np.max(np.abs(on[-1]))  # settled


def test_off_is_the_papers_controller_bit_for_bit(lti_region: LtiRegion) -> None:
    a = RegionController(lti_region, Weights.default()).setup()
    b = RegionController(lti_region, Weights.default(), offset_free=None).setup()
    xa = mismatched_loop(lti_region, a, gain_error=0.1, bias=np.zeros(4))
    xb = mismatched_loop(lti_region, b, gain_error=0.1, bias=np.zeros(4))
    assert np.array_equal(xa, xb)
    assert b.observer is None


def test_no_mismatch_leaves_the_estimate_at_zero(lti_region: LtiRegion) -> None:
    # On its own model the loop converges to the reference, so the estimate returns to rest.
    ctrl = RegionController(lti_region, Weights.default(), offset_free=OffsetFree()).setup()
    xs = mismatched_loop(lti_region, ctrl, gain_error=0.0, bias=np.zeros(4))
    assert ctrl.observer is not None
    assert_allclose(xs[-1], lti_region.x_ss, rtol=0.0, atol=1e-6 * np.abs(lti_region.x_ss).max())


def test_target_solves_the_steady_state_equations(lti_region: LtiRegion) -> None:
    A, B = SCALING.scale_model(lti_region.model.A, lti_region.model.B)
    t = offset_free_design(A, B, OffsetFree())
    rng = np.random.default_rng(0)
    for _ in range(5):
        d = rng.standard_normal(4)
        xs, us = t.M_x @ d, t.M_u @ d
        assert_allclose(xs, A @ xs + B @ us, atol=1e-12)
        assert_allclose(xs[[0, 3]], -d[[0, 3]], atol=1e-12)
        # the smallest input: no component along the null space of the steady-state gain
        G = np.eye(4)[[0, 3]] @ np.linalg.inv(np.eye(4) - A) @ B
        null = np.linalg.svd(G)[2][-1]
        assert abs(float(null @ us)) < 1e-10


def test_target_refuses_an_integrator() -> None:
    with pytest.raises(InvalidInputError, match="integrator"):
        offset_free_design(np.eye(4), np.ones((4, 3)), OffsetFree())


@pytest.mark.parametrize("noise", [0.0, -0.1, 1e5, float("nan")])
def test_bad_noise_is_refused(noise: float) -> None:
    with pytest.raises(InvalidInputError, match="noise"):
        OffsetFree(state_noise=noise)
    with pytest.raises(InvalidInputError, match="noise"):
        OffsetFree(disturbance_noise=noise)


def test_option_round_trips_and_refuses_unknown_keys() -> None:
    option = OffsetFree(state_noise=0.1, disturbance_noise=0.02)
    assert OffsetFree.from_dict(option.to_dict()) == option
    with pytest.raises(InvalidInputError, match="unknown"):
        OffsetFree.from_dict({"gain": 0.1})


def test_kalman_gain_makes_the_estimator_stable(lti_region: LtiRegion) -> None:
    A, B = SCALING.scale_model(lti_region.model.A, lti_region.model.B)
    g = offset_free_design(A, B, OffsetFree())
    A_aug = np.block([[A, np.zeros((4, 4))], [np.zeros((4, 4)), np.eye(4)]])
    C_aug = np.hstack([np.eye(4), np.eye(4)])
    error_dynamics = (np.eye(8) - g.L @ C_aug) @ A_aug
    assert np.max(np.abs(np.linalg.eigvals(error_dynamics))) < 1.0


class _Regions:
    def __init__(self, regions: list[LtiRegion]) -> None:
        self.regions = regions

    def nearest(self, theta: np.ndarray) -> LtiRegion:
        return self.regions[0] if theta[0] < 1200.0 else self.regions[1]


def test_switched_mpc_hands_the_estimate_over() -> None:
    regions = [make_lti_region(np.random.default_rng(7), 0), make_lti_region(
        np.random.default_rng(8), 1)]  # fmt: skip
    mpc = SwitchedMPC(_Regions(regions), [Weights.default()] * 2, offset_free=OffsetFree())
    x = regions[0].x_ss + np.array([5.0e3, 0.0, 0.0, 0.01])
    for _ in range(3):
        mpc.make_step(x, np.array([1000.0, 80.0]))
    first = mpc.controllers[0].observer
    assert first is not None and np.any(first.d != 0.0)
    before = first.estimate.copy()
    second = mpc.controllers[1].observer
    assert second is not None
    fresh = second.estimate.copy()
    mpc.make_step(x, np.array([1400.0, 80.0]))
    # the second region's observer continued from the first's estimate, not from scratch
    restarted = type(second)(second.design.A, second.design.B, SCALING.state, SCALING.input,
                             OffsetFree())  # fmt: skip
    restarted.point(x, regions[1].x_ss, regions[1].u_ss)
    assert not np.allclose(second.estimate, restarted.estimate)
    assert np.array_equal(fresh, np.zeros(8)) and not np.array_equal(before, np.zeros(8))


def test_unreachable_target_does_not_wind_up(lti_region: LtiRegion) -> None:
    # A bias no input within the bounds can cancel: the estimate stops where the target
    # inputs reach a bound instead of growing without limit.
    ctrl = RegionController(
        lti_region, Weights.default(), offset_free=OffsetFree(disturbance_noise=1.0)
    ).setup()
    mismatched_loop(lti_region, ctrl, gain_error=0.0, bias=np.array([5e4, 0.0, 0.0, 0.05]))
    assert ctrl.observer is not None
    d = ctrl.observer.d
    u_target = lti_region.u_ss + SCALING.input * (ctrl.observer.design.M_u @ d)
    assert np.all(u_target >= INPUT_LOWER - 1e-9) and np.all(u_target <= INPUT_UPPER + 1e-9)
