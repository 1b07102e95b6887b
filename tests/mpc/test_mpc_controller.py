"""RegionController and SwitchedMPC on random stable LTI regions."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.mpc import OsqpSettings, RegionController, StateBounds, SwitchedMPC, Weights
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER

from .conftest import LtiRegion, make_lti_region, simulate_lti

OFFSET = np.array([-20.0e3, 15.0e3, -0.04, 0.05])


def test_default_tuning_regulates_to_the_feedforward_point(lti_region: LtiRegion) -> None:
    ctrl = RegionController(lti_region, Weights.default()).setup()
    xs, us = simulate_lti(lti_region, ctrl.make_step, lti_region.x_ss + OFFSET, 300)
    scaled = (xs[-1] - lti_region.x_ss) / np.array([1e4, 1e4, 0.02, 0.03])
    assert np.max(np.abs(scaled)) < 1e-3
    assert np.all(us >= INPUT_LOWER) and np.all(us <= INPUT_UPPER)
    st = ctrl.stats
    assert st.n_solves == 300 == st.n_unconstrained + st.n_box + st.n_state_qp + st.n_osqp


def test_auto_and_osqp_solvers_give_the_same_closed_loop(lti_region: LtiRegion) -> None:
    w = Weights(np.eye(4), np.eye(4), 0.02 * np.eye(3))  # low R: inputs saturate
    auto = RegionController(lti_region, w).setup()
    osqp = RegionController(lti_region, w, solver="osqp").setup()
    x0 = lti_region.x_ss + 3 * OFFSET
    _, ua = simulate_lti(lti_region, auto.make_step, x0, 120)
    _, uo = simulate_lti(lti_region, osqp.make_step, x0, 120)
    assert auto.stats.n_box > 0, "the scenario must exercise the box active set"
    assert osqp.stats.n_osqp == 120 and osqp.stats.n_failed == 0
    assert_allclose(ua, uo, atol=1e-4, rtol=0)  # % open; OSQP eps 1e-7 in scaled units


def test_dual_active_set_and_osqp_give_the_same_closed_loop_on_a_binding_bound(
    lti_region: LtiRegion,
) -> None:
    hi = lti_region.x_ss[3] + 0.01  # F_egr starts 0.05 above the region's point
    bounds = StateBounds(np.full(4, -np.inf), np.array([np.inf, np.inf, np.inf, hi]))
    auto = RegionController(lti_region, Weights.default(), state_bounds=bounds).setup()
    osqp = RegionController(lti_region, Weights.default(), state_bounds=bounds, solver="osqp")
    x0 = lti_region.x_ss + OFFSET
    xa, ua = simulate_lti(lti_region, auto.make_step, x0, 100)
    _, uo = simulate_lti(lti_region, osqp.setup().make_step, x0, 100)
    assert auto.stats.n_state_qp > 0 and auto.stats.n_osqp == 0
    assert np.max(xa[1:, 3]) <= hi + 1e-9  # the bound binds and holds on the model
    assert_allclose(ua, uo, atol=1e-6, rtol=0)  # % open; OSQP eps 1e-7 in scaled units


def test_state_bounds_are_soft_and_counted(lti_region: LtiRegion) -> None:
    # An upper bound on F_egr far below the start: one sample cannot reach it, so the hard
    # QP is infeasible at first (soft QP on OSQP, slack used); then the bound is met and
    # binds (the hard QP is feasible: the dual active set solves it).
    hi = lti_region.x_ss[3] - 0.3
    bounds = StateBounds(np.full(4, -np.inf), np.array([np.inf, np.inf, np.inf, hi]))
    ctrl = RegionController(lti_region, Weights.default(), state_bounds=bounds).setup()
    xs, _ = simulate_lti(lti_region, ctrl.make_step, lti_region.x_ss + OFFSET, 100)
    st = ctrl.stats
    assert st.n_osqp > 0 and st.n_failed == 0 and st.n_state_qp > 50
    assert st.n_solves == st.n_unconstrained + st.n_box + st.n_state_qp + st.n_osqp
    assert st.max_slack > 1.0  # the bound was out of reach at the start: slack, no crash
    assert np.max(xs[50:, 3]) <= hi + 1e-6


def test_make_step_validates_and_requires_setup(lti_region: LtiRegion) -> None:
    ctrl = RegionController(lti_region, Weights.default())
    with pytest.raises(InvalidInputError, match="setup"):
        ctrl.make_step(lti_region.x_ss)
    ctrl.setup()
    with pytest.raises(InvalidInputError):
        ctrl.make_step(np.zeros(3))
    with pytest.raises(InvalidInputError):
        RegionController(lti_region, Weights.default(), solver="qpoases")  # type: ignore[arg-type]


def test_make_step_is_deterministic(lti_region: LtiRegion) -> None:
    runs = []
    for _ in range(2):
        ctrl = RegionController(lti_region, Weights(np.eye(4), np.eye(4), 0.05 * np.eye(3)))
        runs.append(simulate_lti(lti_region, ctrl.setup().make_step, lti_region.x_ss + OFFSET, 60))
    assert np.array_equal(runs[0][1], runs[1][1])


@dataclass
class _Regions:
    regions: list[LtiRegion]

    def nearest(self, theta: np.ndarray) -> LtiRegion:
        return min(self.regions, key=lambda r: abs(r.theta[0] - theta[0]))


class _ShiftedFeedforward:
    """Feedforward map whose u_r* moves with speed (to check it is used)."""

    def at(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x_r = np.array([150.0e3, 170.0e3, 0.2, 0.1])
        u_r = np.array([60.0, 40.0, 55.0 + (theta[0] - 1000.0) / 100.0])
        return x_r, u_r, x_r[[0, 3]]


def test_switched_mpc_picks_the_nearest_region_and_uses_the_map() -> None:
    rng = np.random.default_rng(5)
    regions = _Regions([make_lti_region(rng, i) for i in range(3)])
    w = {i: Weights.default() for i in range(3)}
    mpc = SwitchedMPC(regions, w, feedforward_map=_ShiftedFeedforward()).setup()
    x = regions.regions[0].x_ss
    seen = []
    for n_e in (1000.0, 1150.0, 1300.0, 1500.0, 1900.0):
        u = mpc.make_step(x, np.array([n_e, 80.0]))
        seen.append(mpc.active_index)
        # at the feedforward state the command is exactly u_r*
        assert_allclose(u, _ShiftedFeedforward().at(np.array([n_e, 80.0]))[1], atol=1e-9)
    assert seen == [0, 0, 1, 1, 2]
    assert mpc.stats.n_solves == 5


def test_switched_mpc_needs_weights_for_every_region() -> None:
    rng = np.random.default_rng(6)
    regions = _Regions([make_lti_region(rng, i) for i in range(2)])
    with pytest.raises(InvalidInputError, match="region 1"):
        SwitchedMPC(regions, [Weights.default()])


def test_failed_osqp_solves_are_counted_and_the_loop_goes_on(lti_region: LtiRegion) -> None:
    starved = OsqpSettings(max_iter=2, polishing=False, eps_abs=1e-12, eps_rel=1e-12)
    ctrl = RegionController(
        lti_region, Weights.default(), solver="osqp", osqp_settings=starved
    ).setup()
    _, us = simulate_lti(lti_region, ctrl.make_step, lti_region.x_ss + 3 * OFFSET, 20)
    assert ctrl.stats.n_failed + ctrl.stats.n_osqp_inaccurate > 0
    assert ctrl.stats.n_osqp == 20
    assert np.all(np.isfinite(us)) and np.all(us >= INPUT_LOWER) and np.all(us <= INPUT_UPPER)
