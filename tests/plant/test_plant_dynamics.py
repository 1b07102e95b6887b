"""Dynamic behaviour of AirPath4: non-minimum phase, integration accuracy, linear models."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.plant import AirPath4, default_regions, steady_state

PLANT = AirPath4()
THETA = (1500.0, 110.0)
U0 = np.array([100.0, 80.0, 75.0])


@pytest.fixture(scope="module")
def start():
    return steady_state(PLANT, U0, THETA)


def test_vgt_step_shows_non_minimum_phase_dip_in_compressor_flow(start):
    u1 = U0 + np.array([0.0, 0.0, -10.0])  # VGT 75 → 65 %
    traj = PLANT.simulate(start.x, u1, THETA, 0.01, 300)
    w_c = traj[:, 2]
    assert w_c[-1] > w_c[0] + 1e-3  # closing the VGT raises the flow in the end ...
    dip = np.argmin(w_c)
    assert 0 < dip < 50  # ... after an initial dip within the first 0.5 s
    assert w_c[dip] < w_c[0] - 5e-4


def test_closed_loop_step_reproduces_fine_reference_integration(start):
    u1 = U0 + np.array([-20.0, -20.0, -10.0])
    fine = PLANT.simulate(start.x, u1, THETA, 0.001, 3000)[::20]
    coarse = PLANT.simulate(start.x, u1, THETA, 0.02, 150)  # T_s with 10 ms sub-steps
    step_size = np.abs(fine[-1] - fine[0])
    error = np.max(np.abs(coarse - fine), axis=0)
    assert np.all(error <= 0.005 * step_size)


def test_step_matches_simulate_and_keeps_x_unchanged(start):
    x0 = start.x.copy()
    x1 = PLANT.step(x0, U0 + np.array([0, 0, -5]), THETA, 0.02)
    assert_allclose(x0, start.x)
    traj = PLANT.simulate(start.x, U0 + np.array([0, 0, -5]), THETA, 0.02, 1)
    assert_allclose(x1, traj[1], rtol=1e-12)


def test_rk4_at_50_ms_would_not_be_used_sub_steps_keep_it_stable(start):
    # A 50 ms interval is split into five 10 ms sub-steps, so it stays accurate.
    u1 = U0 + np.array([0.0, -10.0, -5.0])
    a = PLANT.simulate(start.x, u1, THETA, 0.05, 40)
    b = PLANT.simulate(start.x, u1, THETA, 0.01, 200)[::5]
    assert_allclose(a, b, rtol=1e-10)


def test_rhs_batch_equals_rowwise_rhs():
    rng = np.random.default_rng(0)
    region = default_regions()[5]
    X = region.x_ss * (1 + 0.05 * rng.standard_normal((16, 4)))
    U = np.clip(region.u_ss + 5 * rng.standard_normal((16, 3)), 20, 80)
    Theta = np.tile(region.theta, (16, 1))
    batch = PLANT.rhs_batch(X, U, Theta)
    rows = np.array([PLANT.rhs(x, u, t) for x, u, t in zip(X, U, Theta, strict=True)])
    assert_allclose(batch, rows, rtol=1e-9, atol=1e-9)


def _linear_prediction_error(region, du):
    """Max |linear − nonlinear| deviation over 1 s per state, relative to the response."""
    n = 50  # 1 s at T_s = 20 ms
    nonlinear = PLANT.simulate(region.x_ss, region.u_ss + du, region.theta, 0.02, n)
    dx_nl = nonlinear - region.x_ss
    dx_lin = np.zeros((n + 1, 4))
    A, B = region.model.A, region.model.B
    for k in range(n):
        dx_lin[k + 1] = A @ dx_lin[k] + B @ du
    scale = np.max(np.abs(dx_nl), axis=0)
    assert np.all(scale > 0)
    return np.max(np.abs(dx_lin - dx_nl), axis=0) / scale


@pytest.mark.parametrize("index", range(12))
def test_region_linear_model_predicts_small_step_response(index):
    region = default_regions()[index]
    large = _linear_prediction_error(region, np.array([-2.0, -2.0, -2.0]))
    small = _linear_prediction_error(region, np.array([-0.5, -0.5, -0.5]))
    assert np.all(large < 0.1), large
    # The mismatch is the plant's curvature: it shrinks in proportion to the step.
    assert np.all(small < 0.35 * large + 1e-3), (small, large)


def test_starved_intake_keeps_a_positive_pressure():
    # Throttle at its 5 % bound with EGR closed: the cylinders drain the intake, but their
    # air flow vanishes with p_im, so the pressure settles low and positive.
    traj = PLANT.simulate([120e3, 130e3, 0.1, 0.05], [5.0, 0.0, 20.0], (1500.0, 150.0), 0.02, 1500)
    assert np.all(np.isfinite(traj))
    assert np.all(traj[:, 0] > 0.0)
    assert traj[-1, 0] < 20e3
