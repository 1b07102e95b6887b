"""The EUDC truck profile."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.plant import eudc_profile, load_parameters
from mpctune.plant.cycle import fuel_for_torque


@pytest.fixture(scope="module")
def profile():
    return eudc_profile(0.02)


def test_profile_covers_expected_speed_and_fuel_ranges(profile):
    assert profile.t[0] == 0 and profile.t[-1] == pytest.approx(400.0)
    assert_allclose(np.diff(profile.t), 0.02, atol=1e-9)
    assert profile.n_e.min() == pytest.approx(600.0)
    assert 1800.0 < profile.n_e.max() < 1860.0  # ≈ 1840 rpm in 2nd gear at 35 km/h
    assert profile.u_delta.min() == pytest.approx(1.0)  # fuel cut when braking
    assert 180.0 < profile.u_delta.max() < 220.0  # ≈ 200 mg/cycle at full acceleration
    assert profile.speed_kmh.max() == pytest.approx(120.0)


def test_idle_when_declutched_and_speed_follows_wheels(profile):
    idle = profile.gear == 0
    assert_allclose(profile.n_e[idle], 600.0)
    # Idle fuel balances friction at 600 rpm (the spec's "600 rpm / 6 mg" idle point).
    assert_allclose(profile.u_delta[(profile.t > 1) & (profile.t < 19)], 6.2, atol=0.2)
    k = np.searchsorted(profile.t, 100.0)  # 70 km/h in 5th gear
    expected = 70 / 3.6 * 2.7 / 0.48 * 60 / (2 * np.pi)
    assert profile.n_e[k] == pytest.approx(expected, rel=1e-9)


def test_fuel_inverts_the_torque_model():
    p = load_parameters()
    n_e = np.array([1000.0, 1500.0])
    torque = np.array([500.0, 1200.0])
    u = fuel_for_torque(torque, n_e, p)
    big_n = n_e / 1000
    friction = p.c_fr1 * big_n**2 + p.c_fr2 * big_n + p.c_fr3
    m_e = (
        p.eta_igch * (1 - p.r_c ** (1 - p.gamma_cyl)) * u * 1e-6 * p.q_HV * p.n_cyl
        - p.V_d * 1e5 * friction
    ) / (4 * np.pi)
    assert_allclose(m_e, torque, rtol=1e-12)


def test_bad_sample_time_is_refused():
    with pytest.raises(InvalidInputError, match="dt"):
        eudc_profile(0.0)
