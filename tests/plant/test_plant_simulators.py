"""The plants' stateful simulators and the higher-fidelity WahlstromEriksson model."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.plant import (
    AirPath4,
    PlantSimulator,
    WahlstromEriksson,
    steady_state,
    step_kernel,
)

THETA = (1500.0, 110.0)
U0 = np.array([100.0, 80.0, 75.0])


@pytest.fixture(scope="module")
def we():
    return WahlstromEriksson()


def test_airpath4_simulator_starts_at_steady_state_and_steps_like_the_kernel():
    plant = AirPath4()
    sim = plant.simulator(U0, THETA)
    assert isinstance(sim, PlantSimulator)
    x0 = steady_state(plant, U0, THETA).x
    assert_allclose(sim.mpc_state, x0)
    assert_allclose(sim.outputs, x0[[0, 3]])
    u1 = U0 + np.array([0.0, -10.0, -10.0])
    ws = np.zeros(1)
    x = x0
    for _ in range(5):
        x = step_kernel(x, u1, np.array(THETA), 0.02, plant.vector, ws)
        sim.make_step(u1, THETA, 0.02)
    assert_allclose(sim.mpc_state, x, rtol=1e-10)
    assert sim.time == pytest.approx(0.1)


def test_wahlstrom_steady_state_is_airpath4_steady_state(we):
    sim = we.simulator(U0, THETA)
    assert isinstance(sim, PlantSimulator)
    x4 = steady_state(None, U0, THETA).x
    assert_allclose(sim.mpc_state, x4, rtol=1e-6)
    # It stays there when the inputs do not change.
    for _ in range(25):
        sim.make_step(U0, THETA, 0.02)
    assert_allclose(sim.mpc_state, x4, rtol=1e-6)
    assert 0.0 < sim.state[2] < 0.2314  # intake oxygen below ambient with EGR


def test_wahlstrom_actuator_delays(we):
    sim = we.simulator(U0, THETA)
    y0 = sim.outputs.copy()
    u1 = U0 + np.array([0.0, -60.0, 0.0])  # EGR step: acts after τ_degr = 65 ms
    for _ in range(3):  # 60 ms
        sim.make_step(u1, THETA, 0.02)
    assert_allclose(sim.outputs, y0, rtol=1e-9)
    for _ in range(10):
        sim.make_step(u1, THETA, 0.02)
    assert sim.outputs[1] < y0[1] - 0.01


def test_wahlstrom_vgt_step_moves_boost_like_airpath4(we):
    sim = we.simulator(U0, THETA)
    ref = AirPath4().simulator(U0, THETA)
    u1 = U0 + np.array([0.0, 0.0, -10.0])
    for _ in range(150):  # 3 s
        sim.make_step(u1, THETA, 0.02)
        ref.make_step(u1, THETA, 0.02)
    # Both models settle toward the same new equilibrium (same static model).
    x_new = steady_state(None, u1, THETA).x
    assert_allclose(ref.mpc_state[0], x_new[0], rtol=2e-3)
    assert_allclose(sim.mpc_state[0], x_new[0], rtol=2e-2)
