"""The turbo power balance behind W_c*, and finiteness of the right-hand side."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from mpctune.plant import AirPath4, default_regions
from mpctune.plant.parameters import OMEGA_HI, OMEGA_LO
from mpctune.plant.submodels import (
    blade_speed_scale,
    compressor_head,
    compressor_ratio,
    cylinder_flows,
    exhaust_temperature,
    turbine_flow,
)
from mpctune.plant.turbo import balance_speed, power_surplus

PLANT = AirPath4()
P = PLANT.vector


def _turbo_terms(x, u, theta):
    w_ei, w_f = cylinder_flows(x[0], theta[0], theta[1], P)
    t_em = exhaust_temperature(x[0], x[1], w_f, w_ei + w_f, P)
    w_t, expansion = turbine_flow(x[1], t_em, u[2], P)
    head, chi2 = compressor_head(compressor_ratio(x[0], x[2], u[0], P), P)
    return w_t, t_em, expansion, blade_speed_scale(t_em, expansion, P), head, chi2


def test_balance_speed_is_a_root_and_independent_of_the_warm_start():
    region = default_regions()[7]
    terms = _turbo_terms(region.x_ss, region.u_ss, region.theta)
    cold = balance_speed(*terms, P, 0.0)
    assert P[OMEGA_LO] < cold < P[OMEGA_HI]
    assert abs(power_surplus(cold, *terms, P)) < 1e-6 * power_surplus(P[OMEGA_LO], *terms, P)
    # Turbine surplus below the root, deficit above: the turbo speed is stable there.
    assert power_surplus(0.9 * cold, *terms, P) > 0 > power_surplus(1.1 * cold, *terms, P)
    for guess in (0.5 * cold, 0.999 * cold, 1.01 * cold, 1.5 * cold, 15999.0):
        assert_allclose(balance_speed(*terms, P, guess), cold, rtol=1e-10)


def test_no_root_rule_takes_the_end_the_turbo_is_driven_to():
    region = default_regions()[7]
    w_t, t_em, expansion, bsr, _, _ = _turbo_terms(region.x_ss, region.u_ss, region.theta)
    # Compressor outlet at ambient (Π_c = 1): no compressor power, surplus everywhere.
    assert balance_speed(w_t, t_em, expansion, bsr, 0.0, -P[OMEGA_LO], P, 0.0) == P[OMEGA_HI]
    # Next to no turbine flow against a pressure ratio of 1.5: deficit everywhere, the turbo
    # runs down to the lower end.
    head, chi2 = compressor_head(1.5, P)
    assert balance_speed(1e-9, t_em, expansion, bsr, head, chi2, P, 0.0) == P[OMEGA_LO]
    assert balance_speed(1e-9, t_em, expansion, bsr, head, chi2, P, 5000.0) == P[OMEGA_LO]


@settings(max_examples=300, deadline=None)
@given(
    p_im=st.floats(3e4, 4e5),
    p_em=st.floats(3e4, 5e5),
    w_c=st.floats(-0.1, 1.0),
    f_egr=st.floats(0.0, 1.0),
    u_thr=st.floats(0.0, 100.0),
    u_egr=st.floats(0.0, 100.0),
    u_vgt=st.floats(20.0, 100.0),
    n_e=st.floats(500.0, 2000.0),
    u_delta=st.floats(1.0, 250.0),
)
def test_rhs_is_finite_over_the_envelope(p_im, p_em, w_c, f_egr, u_thr, u_egr, u_vgt, n_e, u_delta):
    dx = PLANT.rhs([p_im, p_em, w_c, f_egr], [u_thr, u_egr, u_vgt], [n_e, u_delta])
    assert np.all(np.isfinite(dx))
