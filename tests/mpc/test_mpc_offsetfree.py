"""Offset-free MPC: zero steady-state error under constant mismatch; unchanged when off."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.mpc import SCALING, OffsetFree, RegionController, SwitchedMPC, Weights
from mpctune.mpc.offsetfree import disturbance_target
from mpctune.plant import INPUT_LOWER, INPUT_UPPER

from .conftest import LtiRegion, make_lti_region

N = 800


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
    # The guarantee needs a converging loop: a slow integral (α = 0.02) converges on every
    # seed here; α = 0.05 limit-cycles on seed 3 against its input bounds.
    free = RegionController(region, Weights.default(), offset_free=OffsetFree(0.02)).setup()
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
    t = disturbance_target(A, B)
    rng = np.random.default_rng(0)
    for _ in range(5):
        d = rng.standard_normal(2)
        xs, us = t.M_x @ d, t.M_u @ d
        assert_allclose(xs, A @ xs + B @ us, atol=1e-12)
        assert_allclose(xs[[0, 3]], -d, atol=1e-12)
        # the smallest input: no component along the null space of the steady-state gain
        G = np.eye(4)[[0, 3]] @ np.linalg.inv(np.eye(4) - A) @ B
        null = np.linalg.svd(G)[2][-1]
        assert abs(float(null @ us)) < 1e-10


def test_target_refuses_an_integrator() -> None:
    with pytest.raises(InvalidInputError, match="integrator"):
        disturbance_target(np.eye(4), np.ones((4, 3)))


@pytest.mark.parametrize("gain", [0.0, -0.1, 1.5, float("nan")])
def test_bad_gain_is_refused(gain: float) -> None:
    with pytest.raises(InvalidInputError, match="gain"):
        OffsetFree(gain)


def test_option_round_trips_and_refuses_unknown_keys() -> None:
    assert OffsetFree.from_dict(OffsetFree(0.2).to_dict()) == OffsetFree(0.2)
    with pytest.raises(InvalidInputError, match="unknown"):
        OffsetFree.from_dict({"gian": 0.1})


class _Regions:
    def __init__(self, regions: list[LtiRegion]) -> None:
        self.regions = regions

    def nearest(self, theta: np.ndarray) -> LtiRegion:
        return self.regions[0] if theta[0] < 1200.0 else self.regions[1]


def test_switched_mpc_hands_the_estimate_over() -> None:
    regions = [make_lti_region(np.random.default_rng(7), 0), make_lti_region(
        np.random.default_rng(8), 1)]  # fmt: skip
    mpc = SwitchedMPC(_Regions(regions), [Weights.default()] * 2, offset_free=OffsetFree(0.2))
    x = regions[0].x_ss + np.array([5.0e3, 0.0, 0.0, 0.01])
    for _ in range(3):
        mpc.make_step(x, np.array([1000.0, 80.0]))
    first = mpc.controllers[0].observer
    assert first is not None and np.any(first.d != 0.0)
    before = first.d.copy()
    mpc.make_step(x, np.array([1400.0, 80.0]))
    second = mpc.controllers[1].observer
    assert second is not None
    step = 0.2 * (x[[0, 3]] - regions[1].x_ss[[0, 3]]) / SCALING.state[[0, 3]]
    assert_allclose(second.d, before + step, rtol=1e-12)


def test_unreachable_target_does_not_wind_up(lti_region: LtiRegion) -> None:
    # A bias no input within the bounds can cancel: the estimate stops where the target
    # inputs reach a bound instead of growing without limit.
    ctrl = RegionController(lti_region, Weights.default(), offset_free=OffsetFree(0.2)).setup()
    mismatched_loop(lti_region, ctrl, gain_error=0.0, bias=np.array([5e4, 0.0, 0.0, 0.05]))
    assert ctrl.observer is not None
    d = ctrl.observer.d
    u_target = lti_region.u_ss + SCALING.input * (ctrl.observer.target.M_u @ d)
    assert np.all(u_target >= INPUT_LOWER - 1e-9) and np.all(u_target <= INPUT_UPPER + 1e-9)
