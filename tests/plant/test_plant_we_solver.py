"""The higher-fidelity plant's compressor-flow solve: warm start equals the cold solve."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.plant import default_regions
from mpctune.plant.submodels import compressor_flow, compressor_ratio
from mpctune.plant.wahlstrom import WahlstromEriksson, compressor_flow_at


@pytest.fixture(scope="module")
def states() -> list[tuple[np.ndarray, float]]:
    """(state, throttle) at each region's steady state."""
    we = WahlstromEriksson()
    return [(we.steady_state(r.u_ss, r.theta), float(r.u_ss[0])) for r in default_regions()]


def test_warm_start_finds_the_cold_root(states: list[tuple[np.ndarray, float]]) -> None:
    """From guesses 0.1–20 % off (and absurd ones) the secant path returns the same root."""
    p = WahlstromEriksson().vector
    rng = np.random.default_rng(3)
    for x, u_thr in states:
        for _ in range(20):
            p_im = x[0] * rng.uniform(0.9, 1.1)
            omega = x[4] * rng.uniform(0.9, 1.1)
            cold = compressor_flow_at(p_im, omega, u_thr, p)
            residual = compressor_flow(omega, compressor_ratio(p_im, cold, u_thr, p), p) - cold
            assert abs(residual) < 1e-12
            for factor in (1.001, 0.98, 1.2, 1e-3, 50.0):
                warm = compressor_flow_at(p_im, omega, u_thr, p, cold * factor)
                assert warm == pytest.approx(cold, rel=1e-12, abs=1e-15)


def test_no_guess_is_the_bracketed_solve(states: list[tuple[np.ndarray, float]]) -> None:
    """A non-positive guess means "no guess": exactly the bracketed (Illinois) result."""
    p = WahlstromEriksson().vector
    x, u_thr = states[5]
    assert compressor_flow_at(x[0], x[4], u_thr, p, -1.0) == compressor_flow_at(
        x[0], x[4], u_thr, p
    )
