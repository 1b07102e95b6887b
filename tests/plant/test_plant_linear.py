"""Linearisation and zero-order-hold discretisation."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal

from mpctune.errors import InvalidInputError
from mpctune.plant import AirPath4, LinearModel, default_regions, linearise


def test_jacobians_match_directional_derivatives_of_the_rhs():
    plant = AirPath4()
    region = default_regions()[6]
    model = linearise(plant, region.x_ss, region.u_ss, region.theta)
    rng = np.random.default_rng(3)
    for _ in range(3):
        dx = rng.standard_normal(4) * np.array([200.0, 200.0, 2e-4, 2e-4])
        du = rng.standard_normal(3) * 0.02
        f_plus = plant.rhs(region.x_ss + dx, region.u_ss + du, region.theta)
        f_minus = plant.rhs(region.x_ss - dx, region.u_ss - du, region.theta)
        directional = (f_plus - f_minus) / 2
        assert_allclose(model.A @ dx + model.B @ du, directional, rtol=1e-3, atol=1e-6)
    assert_allclose(model.C, [[1, 0, 0, 0], [0, 0, 0, 1]])
    assert_allclose(model.D, np.zeros((2, 3)))
    assert model.Ts is None


def test_zero_order_hold_matches_scipy():
    region = default_regions()[2]
    cont = region.continuous
    ad, bd, *_ = signal.cont2discrete((cont.A, cont.B, cont.C, cont.D), 0.02, method="zoh")
    assert_allclose(region.model.A, ad, rtol=1e-10, atol=1e-14)
    assert_allclose(region.model.B, bd, rtol=1e-10, atol=1e-14)
    assert region.model.Ts == 0.02


def test_discretise_refuses_discrete_models_and_bad_sample_times():
    model = LinearModel(-np.eye(4), np.ones((4, 3)), np.ones((2, 4)), np.zeros((2, 3)))
    with pytest.raises(InvalidInputError, match="Ts"):
        model.discretise(-0.02)
    with pytest.raises(InvalidInputError, match="already discrete"):
        model.discretise(0.02).discretise(0.02)
