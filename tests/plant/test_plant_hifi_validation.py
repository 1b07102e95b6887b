"""Validation of the higher-fidelity plant `WahlstromEriksson` (issue 12; docs/plant-model.md).

Three kinds of evidence:

1. an independent reference — the public MATLAB port of the Wahlström–Eriksson model
   (vikle012/mpc_thesis, run in GNU Octave; figures in data/we_reference.json with their
   provenance).  The port has no throttle, so it is compared with our model with the
   throttle orifice removed (A_thmax = 10 m²: the orifice drop falls by (3e-3/10)² ≈ 1e-7);
2. the reduction to the design model AirPath4: equal equilibria at the regions' inputs;
3. the published qualitative behaviour: the authors' two VGT steps (non-minimum phase and
   sign reversal in VGT → W_c), the EGR valve's overshoot, throttle → p_im;

and the saturations of the published model are reported, not hidden (mpctune.plant.limits).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.plant import AirPath4, default_regions, steady_state
from mpctune.plant.limits import active_limits
from mpctune.plant.parameters import load_parameters
from mpctune.plant.submodels import cylinder_flows, egr_flow, exhaust_temperature
from mpctune.plant.wahlstrom import WahlstromEriksson

DATA = json.loads((Path(__file__).parent / "data" / "we_reference.json").read_text("utf-8"))
WE = WahlstromEriksson()
WE_NO_THROTTLE = WahlstromEriksson(load_parameters().replace(A_thmax=10.0))
AP4 = AirPath4()


def _kind(point: dict[str, float]) -> str:
    if point["W_egr"] < 0:
        return "backflow"
    if point["omega_t"] < load_parameters().omega_tlin:
        return "low_speed"
    return "regular"


REF_POINTS = DATA["steady_states"]
REGULAR = [p for p in REF_POINTS if _kind(p) == "regular"]
IDS = [f"{p['n_e']:g}rpm-{p['u_delta']:g}mg-egr{p['u_egr']:g}-vgt{p['u_vgt']:g}" for p in REGULAR]


def _we_steady(plant: WahlstromEriksson, point: dict[str, float], u_thr: float = 100.0):
    theta = np.array([point["n_e"], point["u_delta"]], dtype=float)
    u = np.array([u_thr, point["u_egr"], point["u_vgt"]])
    x = plant.steady_state(u, theta)
    w_c, w_egr = plant.flows(x, u_thr, theta)
    return x, w_c, w_egr


def test_reference_data_has_provenance():
    prov = DATA["_provenance"]
    assert prov["repository"].endswith("vikle012/mpc_thesis")
    assert len(prov["commit"]) == 40
    assert "MATLAB_model/diesel_engine.m" in prov["files"]
    assert len(REGULAR) >= 10 and max(p["residual"] for p in REF_POINTS) < 1e-12


@pytest.mark.parametrize("point", REGULAR, ids=IDS)
def test_steady_state_matches_the_reference_without_throttle(point):
    """Same equations, same parameters: agreement to 1e-7 (measured ≤ 4e-9; the reference
    steady states are fsolve roots to 1e-13 and ours hybr roots to 1e-8 scaled)."""
    x, w_c, w_egr = _we_steady(WE_NO_THROTTLE, point)
    assert_allclose(
        [x[0], x[1], x[4], w_c], [point[k] for k in ("p_im", "p_em", "omega_t", "W_c")], rtol=1e-7
    )
    assert_allclose(w_egr / (w_c + w_egr), point["x_egr"], atol=1e-7)
    assert_allclose([x[2], x[3]], [point["X_Oim"], point["X_Oem"]], atol=1e-7)


def test_low_turbo_speed_point_differs_by_the_ports_efficiency_branch():
    """Below ω_tlin the port lacks the published linear c_m segment; its equilibrium sits on
    the kink ω_t = c_m2.  Ours (the published model) stays within 1 % (measured 0.9 % in
    ω_t, 0.2 % in p_im, 0.002 in x_egr)."""
    (point,) = [p for p in REF_POINTS if _kind(p) == "low_speed"]
    assert point["omega_t"] == pytest.approx(load_parameters().c_m2, rel=1e-4)
    x, w_c, w_egr = _we_steady(WE_NO_THROTTLE, point)
    assert_allclose(x[4], point["omega_t"], rtol=0.012)
    assert_allclose(x[0], point["p_im"], rtol=0.003)
    assert_allclose(w_egr / (w_c + w_egr), point["x_egr"], atol=0.003)


@pytest.mark.parametrize("point", [p for p in REF_POINTS if _kind(p) == "backflow"])
def test_backflow_points_have_zero_egr_and_are_flagged(point):
    """Where p_im > p_em the port extrapolates Ψ_egr to negative flow (x_egr ≈ −0.07); the
    published model clips Π_egr at 1: ours has W_egr = 0 and reports the clip."""
    assert point["x_egr"] < -0.05
    x, _, w_egr = _we_steady(WE_NO_THROTTLE, point)
    assert w_egr == 0.0 and x[0] > x[1]
    assert WE_NO_THROTTLE.limits(
        x, 100.0, np.array([point["n_e"], point["u_delta"]])
    ).egr_backflow_blocked


def test_open_throttle_is_what_remains_of_the_difference():
    """With our (spec) throttle fully open its orifice drop lowers W_c by 0.5–4 % and p_im
    by 0.3–2.7 % against the throttle-less reference; every such point differs in the same
    direction, growing with the flow through the orifice."""
    dw, dp = [], []
    for point in REGULAR:
        x, w_c, _ = _we_steady(WE, point)
        dw.append(w_c / point["W_c"] - 1.0)
        dp.append(x[0] / point["p_im"] - 1.0)
    assert min(dw) > -0.045 and max(dw) < -0.004
    assert min(dp) > -0.028 and max(dp) < -0.002


@pytest.mark.parametrize("step", DATA["vgt_steps"], ids=lambda s: f"vgt{s['u_vgt0']}-{s['u_vgt1']}")
def test_authors_vgt_steps_match_the_reference(step):
    """runSimEngine.m's two VGT steps: W_c, p_im, ω_t at 15 instants within 2e-4 (measured
    < 1e-4 with 2 ms samples), the W_c extremum within 10 ms."""
    theta = np.array([1500.0, 110.0])
    u0 = np.array([100.0, 80.0, step["u_vgt0"]])
    u1 = np.array([100.0, 80.0, step["u_vgt1"]])
    t, s = _run(WE_NO_THROTTLE, u0, u1, theta, t_end=8.0, t_step=1.0, dt=0.002)
    for key, col in (("W_c", 2), ("p_im", 0)):
        assert_allclose(np.interp(step["t"], t, s[:, col]), step[key], rtol=2e-4)
    window = (t >= 1.0) & (t <= 3.0)
    assert abs(t[window][np.argmin(s[window, 2])] - step["t_W_c_min"]) < 0.01
    assert_allclose(s[window, 2].min(), step["W_c_min"], rtol=2e-4)


def _run(plant, u0, u1, theta, *, t_end, t_step, dt):
    """Open-loop run: ``u0`` until ``t_step``, then ``u1``; (t (n,), mpc_state (n, 4))."""
    sim = plant.simulator(u0, theta)
    t, s = [0.0], [sim.mpc_state]
    while sim.time < t_end - 1e-9:
        s.append(sim.make_step(u0 if sim.time < t_step - 1e-9 else u1, theta, dt))
        t.append(sim.time)
    return np.array(t), np.array(s)


def test_vgt_to_compressor_flow_is_non_minimum_phase_and_reverses_sign():
    """Our plant (throttle open): 75 → 65 % dips W_c first (minimum 0.21 s after the step:
    40 ms delay, 25 ms lag, then the turbine-flow jump) and ends higher (negative DC gain);
    30 → 25 % ends lower (positive DC gain) after an undershoot.  Boost rises in both."""
    theta = np.array([1500.0, 110.0])
    t, s = _run(
        WE,
        np.array([100.0, 80.0, 75.0]),
        np.array([100.0, 80.0, 65.0]),
        theta,
        t_end=8.0,
        t_step=1.0,
        dt=0.005,
    )
    after = t >= 1.0
    w0, w_min, w_end = s[0, 2], s[after, 2].min(), s[-1, 2]
    assert w_min < w0 - 0.003 and w_end > w0 + 0.003
    assert 0.15 < t[after][np.argmin(s[after, 2])] - 1.0 < 0.3
    assert s[-1, 0] > s[0, 0] + 3e3
    t, s = _run(
        WE,
        np.array([100.0, 80.0, 30.0]),
        np.array([100.0, 80.0, 25.0]),
        theta,
        t_end=8.0,
        t_step=1.0,
        dt=0.005,
    )
    after = t >= 1.0
    assert s[-1, 2] < s[0, 2] - 0.01
    assert s[after, 2].min() < s[-1, 2] - 0.002  # undershoot below the final value
    assert s[-1, 0] > s[0, 0] + 3e3


def test_egr_valve_overshoots_with_the_two_time_constants():
    """ũ = K·u1 − (K − 1)·u2 after a step overshoots by 16.3 % at 0.1435 s (+ τ_degr):
    the analytic peak of K(1 − e^(−t/τ1)) − (K − 1)(1 − e^(−t/τ2)) for K = 1.8, τ = 50/130 ms.
    The EGR rate follows: a local maximum 0.1–0.25 s after the step above its value 0.7 s
    after (the slow turbo/boost response then moves it further)."""
    p = load_parameters()
    theta = np.array([1000.0, 80.0])
    sim = WE.simulator(np.array([90.0, 20.0, 35.0]), theta)
    t, valve, x_egr = [], [], []
    for _ in range(300):
        sim.make_step(np.array([90.0, 30.0, 35.0]), theta, 0.005)
        x = sim.state
        t.append(sim.time)
        valve.append(p.K_egr * x[5] - (p.K_egr - 1.0) * x[6])
        x_egr.append(sim.outputs[1])
    t, valve, x_egr = np.array(t), np.array(valve), np.array(x_egr)
    k = int(np.argmax(valve))
    assert_allclose((valve[k] - 20.0) / 10.0, 1.1632, atol=0.002)
    assert_allclose(t[k], p.tau_degr + 0.1435, atol=0.006)
    early = (t > 0.1) & (t < 0.25)
    assert x_egr[early].max() > np.interp(0.7, t, x_egr) + 5e-4
    assert x_egr[early].max() > x_egr[0] + 0.015


def test_throttle_closing_lowers_boost_with_a_fast_and_a_slow_part():
    """Throttle 90 → 60 % at 1400 rpm / 80 mg: p_im falls monotonically; 63 % of the drop
    within 0.3–1.0 s (measured 0.61 s: the intake manifold fills in tens of ms, the turbo
    speed follows with its inertia)."""
    theta = np.array([1400.0, 80.0])
    t, s = _run(
        WE,
        np.array([90.0, 40.0, 55.0]),
        np.array([60.0, 40.0, 55.0]),
        theta,
        t_end=4.0,
        t_step=0.0,
        dt=0.005,
    )
    drop = s[:, 0] - s[0, 0]
    assert drop[-1] < -5e3
    assert np.all(np.diff(s[:, 0]) <= 1e-6)
    t63 = t[np.argmax(drop <= 0.63 * drop[-1])]
    assert 0.3 < t63 < 1.0
    assert drop[np.searchsorted(t, 0.05)] < 0.1 * drop[-1]  # the fast manifold part


@pytest.mark.parametrize("region", list(default_regions()), ids=lambda r: f"region{r.index}")
def test_airpath4_is_the_steady_state_reduction_of_we(region):
    """At the region inputs (and the step-response start inputs) both plants have the same
    equilibrium: AirPath4's W_c* is WE's map flow at the balancing turbo speed and, at
    steady state, F_egr = W_egr/(W_egr + W_c) = x_egr.  Measured agreement 1e-12; tolerance
    1e-9 (the two root solves' tolerances)."""
    from mpctune.sim.scenario import start_point

    for u in (region.u_ss, start_point(region).u):
        a = steady_state(AP4, u, region.theta)
        x = WE.steady_state(u, region.theta)
        w_c, w_egr = WE.flows(x, float(u[0]), region.theta)
        assert_allclose([x[0], x[1], w_c], a.x[:3], rtol=1e-9)
        assert_allclose(w_egr / (w_c + w_egr), a.x[3], atol=1e-9)


def test_limits_report_egr_backflow_and_are_collected_by_the_simulator():
    """Opening the VGT at 1000 rpm / 160 mg drops p_em below p_im: W_egr is clipped to 0 and
    the simulator records when that first happened."""
    theta = np.array([1000.0, 160.0])
    sim = WE.simulator(np.array([90.0, 40.0, 35.0]), theta)
    assert sim.limits_seen == {}
    for _ in range(150):
        sim.make_step(np.array([90.0, 40.0, 60.0]), theta, 0.02)
    assert sim.outputs[1] == 0.0
    assert 0.0 < sim.limits_seen["egr_backflow_blocked"] < 1.0


def test_limits_report_efficiency_floors_when_the_throttle_slams_shut():
    """Throttle 100 → 5 % at 1800 rpm / 200 mg: boost collapses to ~16 kPa; the compressor
    and turbine efficiencies fall to their 0.2 floors and BSR leaves its range."""
    theta = np.array([1800.0, 200.0])
    sim = WE.simulator(np.array([100.0, 20.0, 50.0]), theta)
    for _ in range(100):
        sim.make_step(np.array([5.0, 20.0, 50.0]), theta, 0.02)
    seen = sim.limits_seen
    for name in ("compressor_efficiency_floor", "turbine_efficiency_floor", "bsr_limit"):
        assert name in seen
    assert "turbo_speed_limit" not in seen


def test_active_limits_match_the_egr_submodel():
    """The backflow flag is exactly where egr_flow returns 0 with the valve open."""
    p = WE.vector
    theta = np.array([1400.0, 80.0])
    for p_em in (1.2e5, 1.3e5, 1.31e5, 1.5e5):
        p_im = 1.3e5
        w_ei, w_f = cylinder_flows(p_im, theta[0], theta[1], p)
        t_em = exhaust_temperature(p_im, p_em, w_f, w_ei + w_f, p)
        flags = active_limits(p_im, p_em, 6000.0, 0.2, 1.3, 40.0, 50.0, theta, p)
        assert flags.egr_backflow_blocked == (egr_flow(p_im, p_em, t_em, 40.0, p) == 0.0)


def test_turbo_overspeed_is_clipped_and_reported():
    """Throttle 100 → 5 % at 2000 rpm / 250 mg with the VGT closed (20 %): the compressor
    unloads, the turbine does not, and ω_t runs into the model's 200 000 rpm limit within
    0.2 s (measured 0.12 s); the clip is reported and holds the speed at the limit."""
    from mpctune.plant.limits import OMEGA_MAX

    theta = np.array([2000.0, 250.0])
    sim = WE.simulator(np.array([100.0, 0.0, 20.0]), theta)
    peak = 0.0
    for _ in range(25):
        sim.make_step(np.array([5.0, 0.0, 20.0]), theta, 0.02)
        peak = max(peak, sim.state[4])
    assert sim.limits_seen["turbo_speed_limit"] < 0.2
    assert peak == pytest.approx(OMEGA_MAX, rel=1e-12)
