"""The compiled closed loop on every plant of a plant set (AirPath4, its variants, WE)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.mpc import RegionController, Weights
from mpctune.plant import RegionSet, default_regions, eudc_profile
from mpctune.plant.actuators import actuator_constants, variant_advance
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.plantset import NAMED_PLANTS, PlantSpec
from mpctune.plant.steady import scaled_rates
from mpctune.sim import TS, cycle_run, step_response
from mpctune.sim.loop import run_compiled_loop
from mpctune.sim.plants import (
    PLANT_AIRPATH4,
    PLANT_VARIANT,
    PLANT_WAHLSTROM,
    CompiledPlant,
    compiled_plant,
    plant_start,
    variant_constants,
)
from mpctune.sim.scenario import airpath4_params, start_point

DEFAULT = Weights.default()
BOX = Weights(np.eye(4), np.eye(4), 0.05 * np.eye(3))  # box path in use
CHATTER = Weights(np.eye(4), np.eye(4), 0.01 * np.eye(3))  # on WE: OSQP on half the samples

# The compiled WE loop runs the Python loop's kernels in the same order: equal to rounding.
WE_RTOL = 1e-12
WE_U_ATOL = 1e-9  # % open


@pytest.fixture(scope="module")
def regions() -> RegionSet:
    return default_regions()


@pytest.mark.parametrize(("index", "weights"), [(0, DEFAULT), (5, CHATTER), (11, BOX)])
def test_compiled_wahlstrom_loop_reproduces_the_python_loop(
    regions: RegionSet, index: int, weights: Weights
) -> None:
    fast = step_response(regions[index], weights, plant="wahlstrom")
    slow = step_response(regions[index], weights, plant="wahlstrom", compiled=False)
    assert fast.plant == slow.plant == "wahlstrom"
    assert_allclose(fast.x, slow.x, rtol=WE_RTOL, atol=0)
    assert_allclose(fast.u, slow.u, rtol=0, atol=WE_U_ATOL)
    assert_allclose(fast.y_norm, slow.y_norm, rtol=0, atol=1e-9)
    assert fast.stats.n_solves == slow.stats.n_solves == 251
    assert fast.stats.n_osqp == slow.stats.n_osqp
    if weights is CHATTER:
        assert fast.stats.n_osqp > 0  # the OSQP re-entry is exercised


def test_wahlstrom_starts_at_its_own_steady_state(regions: RegionSet) -> None:
    r = regions[5]
    resp = step_response(r, DEFAULT, plant=NAMED_PLANTS["wahlstrom"])
    assert_allclose(resp.y_norm[0], [0.0, 0.0], atol=1e-12)
    ap4 = step_response(r, DEFAULT)
    assert abs(resp.y0[0] - ap4.y0[0]) / ap4.y0[0] < 0.05
    assert_allclose(resp.y_norm[-1], [1.0, 1.0], atol=0.1)


def test_airpath4_path_is_the_design_model_kernel(regions: RegionSet) -> None:
    r = regions[4]
    by_name = step_response(r, BOX)
    by_spec = step_response(r, BOX, plant=PlantSpec("airpath4"))
    assert by_name.plant == by_spec.plant == "airpath4"
    ctrl = RegionController(r, BOX).setup()
    theta = np.asarray(r.theta, dtype=np.float64)
    direct = run_compiled_loop(
        ctrl, np.array(start_point(r).x), theta, n_steps=250, dt=TS, params=airpath4_params()
    )
    plant = compiled_plant(NAMED_PLANTS["airpath4"], start_point(r), theta, TS)
    assert plant.kind == PLANT_AIRPATH4
    for resp in (by_name, by_spec):
        assert np.array_equal(resp.x, direct.x) and np.array_equal(resp.u, direct.u)


def test_variant_without_actuator_dynamics_is_airpath4_bit_for_bit(regions: RegionSet) -> None:
    r = regions[7]
    theta = np.asarray(r.theta, dtype=np.float64)
    sp = start_point(r)
    p = airpath4_params()
    const = variant_constants(PlantSpec("no-dynamics"), TS, p)
    z0 = np.concatenate([sp.x, sp.u[1:]])
    variant = CompiledPlant(PLANT_VARIANT, p, z0, np.array(sp.x), np.array(sp.u), const)
    runs = []
    for plant in (variant, compiled_plant(NAMED_PLANTS["airpath4"], sp, theta, TS)):
        ctrl = RegionController(r, CHATTER).setup()
        runs.append(run_compiled_loop(ctrl, sp.x, theta, n_steps=250, dt=TS, params=p, plant=plant))
    assert np.array_equal(runs[0].x, runs[1].x) and np.array_equal(runs[0].u, runs[1].u)
    assert runs[0].codes.tolist().count(1) > 0  # box path in use
    # the actuator states follow the commands at once (no lag): position k+1 = command k
    assert np.array_equal(runs[0].z[1:, 4:], runs[0].u[:-1, 1:])


def _open_loop(const: np.ndarray, u: np.ndarray, z0: np.ndarray, u0: np.ndarray) -> np.ndarray:
    theta = np.asarray(default_regions()[5].theta, dtype=np.float64)
    z = np.zeros((len(u) + 1, 6))
    z[0] = z0
    omega = np.zeros(1)
    for k in range(len(u)):
        z[k + 1] = variant_advance(z[k], k, u, u0, theta, TS, airpath4_params(), const, omega)
    return z


def test_a_transport_delay_holds_the_input_effect_back() -> None:
    sp = start_point(default_regions()[5])
    u0 = np.array(sp.u)
    z0 = np.concatenate([sp.x, u0[1:]])
    step = np.tile(u0 + np.array([0.0, -10.0, 5.0]), (40, 1))  # EGR closes, VGT opens at t = 0
    delayed = _open_loop(actuator_constants(TS, 4, 0.06, 0.04), step, z0, u0)
    undelayed = _open_loop(actuator_constants(TS, 4, 0.0, 0.0), step, z0, u0)
    held = _open_loop(actuator_constants(TS, 4, 0.0, 0.0), np.tile(u0, (40, 1)), z0, u0)
    # VGT after 40 ms (2 samples), EGR after 60 ms (3): until then the plant is at rest
    assert np.array_equal(delayed[:3], held[:3])
    assert not np.array_equal(delayed[3], held[3])
    assert np.all(delayed[:3, 5] == u0[2]) and np.all(delayed[3:, 5] == step[0, 2])
    assert np.all(delayed[:4, 4] == u0[1]) and np.all(delayed[4:, 4] == step[0, 1])
    assert np.all(undelayed[1:, 4:] == step[0, 1:])
    # from rest the delayed response is the undelayed one shifted by the delays
    both = actuator_constants(TS, 4, 0.04, 0.04)
    shifted = _open_loop(both, step, z0, u0)
    assert_allclose(shifted[2:, :4], undelayed[:-2, :4], rtol=1e-9)
    # the throttle is not delayed
    throttle = np.tile(u0 + np.array([-30.0, 0.0, 0.0]), (5, 1))
    moved = _open_loop(actuator_constants(TS, 4, 0.06, 0.04), throttle, z0, u0)
    assert np.array_equal(moved, _open_loop(actuator_constants(TS, 4, 0.0, 0.0), throttle, z0, u0))
    assert held[1, 0] - moved[1, 0] > 10.0  # Pa: p_im falls within the first sample
    assert abs(held[1, 0] - held[0, 0]) < 1e-3  # Pa: while the held plant stays at rest


def test_a_lag_is_integrated_exactly() -> None:
    sp = start_point(default_regions()[5])
    u0 = np.array(sp.u)
    z0 = np.concatenate([sp.x, u0[1:]])
    cmd = u0 + np.array([0.0, -10.0, 5.0])
    z = _open_loop(actuator_constants(TS, 4, 0.0, 0.0, 0.09, 0.025), np.tile(cmd, (30, 1)), z0, u0)
    t = np.arange(31) * TS
    assert_allclose(z[:, 4], cmd[1] + (u0[1] - cmd[1]) * np.exp(-t / 0.09), rtol=1e-13)
    assert_allclose(z[:, 5], cmd[2] + (u0[2] - cmd[2]) * np.exp(-t / 0.025), rtol=1e-13)


def test_lagged_variants_in_closed_loop(regions: RegionSet) -> None:
    r = regions[5]
    ap4 = step_response(r, DEFAULT)
    lag = step_response(r, DEFAULT, plant="airpath4-lag")
    assert lag.plant == "airpath4-lag"
    assert np.array_equal(lag.y0, ap4.y0)  # no scaled parameter: the design model's start
    assert np.max(np.abs(lag.y_norm - ap4.y_norm)) > 0.01  # the lags and delays show
    assert_allclose(lag.y_norm[-1], [1.0, 1.0], atol=5e-3)
    slow = step_response(r, DEFAULT, plant="airpath4-lag-slow")
    spec = NAMED_PLANTS["airpath4-lag-slow"]
    z0, u0 = plant_start(spec, start_point(r), np.asarray(r.theta))
    assert_allclose(z0, slow.x[0], rtol=0, atol=0)
    at_rest = scaled_rates(AirPath4(spec.parameters()), slow.x[0], u0, r.theta)
    assert np.max(np.abs(at_rest)) < 1e-8  # at rest: its own feedforward inputs
    assert_allclose(slow.y0, ap4.y0, rtol=1e-6)  # ... for the same start outputs
    assert np.max(np.abs(u0 - start_point(r).u)) > 0.5  # % open: other inputs than AirPath4's
    for spec_name, resp in (("airpath4-lag", lag), ("airpath4-lag-slow", slow)):
        ref = step_response(r, DEFAULT, plant=spec_name, compiled=False)
        assert_allclose(resp.x, ref.x, rtol=WE_RTOL, atol=0)
        assert_allclose(resp.u, ref.u, rtol=0, atol=WE_U_ATOL)


def test_compiled_plants_pick_their_kernel(regions: RegionSet) -> None:
    sp, theta = start_point(regions[0]), np.asarray(regions[0].theta)
    kinds = {n: compiled_plant(NAMED_PLANTS[n], sp, theta, TS) for n in NAMED_PLANTS}
    assert kinds["airpath4"].kind == PLANT_AIRPATH4
    assert kinds["wahlstrom"].kind == PLANT_WAHLSTROM and kinds["wahlstrom"].z0.shape == (8,)
    lag = kinds["airpath4-lag"]
    assert lag.kind == PLANT_VARIANT and lag.z0.shape == (6,)
    # 5 ms sub-steps put the 65 ms / 40 ms delays on the grid: 13 and 8 sub-steps
    assert_allclose(lag.const, [4.0, 13.0, 8.0, 0.09, 0.025], rtol=0, atol=0)


def test_runs_are_deterministic(regions: RegionSet) -> None:
    for plant in ("wahlstrom", "airpath4-lag-slow"):
        a = step_response(regions[2], CHATTER, plant=plant)
        b = step_response(regions[2], CHATTER, plant=plant)
        assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


def test_unknown_plants_are_refused(regions: RegionSet) -> None:
    with pytest.raises(InvalidInputError):
        step_response(regions[0], DEFAULT, plant="diesel")
    with pytest.raises(InvalidInputError):
        step_response(regions[0], DEFAULT, plant=3)  # type: ignore[arg-type]


@dataclass(frozen=True)
class _Slice:
    t: np.ndarray
    n_e: np.ndarray
    u_delta: np.ndarray


def _eudc_slice(t0: float, t1: float) -> _Slice:
    p = eudc_profile()
    keep = (p.t >= t0) & (p.t < t1)
    return _Slice(p.t[keep], p.n_e[keep], p.u_delta[keep])


def test_compiled_cycle_on_wahlstrom_reproduces_the_python_loop() -> None:
    profile = _eudc_slice(40.0, 46.0)
    w = [BOX] * 12
    fast = cycle_run(w, plant="wahlstrom", profile=profile)
    slow = cycle_run(w, plant="wahlstrom", profile=profile, compiled=False)
    assert fast.plant == "wahlstrom" and fast.n_switches >= 1
    assert np.array_equal(fast.region_index, slow.region_index)
    assert_allclose(fast.x, slow.x, rtol=WE_RTOL, atol=0)
    assert_allclose(fast.u, slow.u, rtol=0, atol=WE_U_ATOL)
    assert fast.stats.n_solves == slow.stats.n_solves == len(profile.t)


def test_compiled_cycle_on_a_lagged_variant_reproduces_the_python_loop() -> None:
    profile = _eudc_slice(40.0, 44.0)
    w = [BOX] * 12
    fast = cycle_run(w, plant="airpath4-lag-fast", profile=profile)
    slow = cycle_run(w, plant="airpath4-lag-fast", profile=profile, compiled=False)
    assert fast.plant == "airpath4-lag-fast"
    assert_allclose(fast.x, slow.x, rtol=WE_RTOL, atol=0)
    assert_allclose(fast.u, slow.u, rtol=0, atol=WE_U_ATOL)
    assert np.all(np.isfinite(fast.y)) and fast.stats.n_failed == 0
