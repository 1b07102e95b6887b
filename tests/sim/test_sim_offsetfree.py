"""The offset-free controller in the closed loops: compiled equals Python, offsets removed."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.mpc import OffsetFree, Weights
from mpctune.plant import default_regions
from mpctune.sim import cycle_run, step_response

REGIONS = (1, 6, 10)


@pytest.mark.parametrize("plant", ["airpath4", "wahlstrom", "airpath4-lag-slow"])
def test_compiled_offset_free_loop_equals_the_python_loop(plant: str) -> None:
    region = default_regions()[6]
    a = step_response(region, Weights.default(), plant=plant, offset_free=OffsetFree())
    b = step_response(
        region, Weights.default(), plant=plant, offset_free=OffsetFree(), compiled=False
    )
    np.testing.assert_allclose(a.y, b.y, rtol=1e-12, atol=0.0)
    np.testing.assert_allclose(a.u, b.u, rtol=0.0, atol=1e-9)


def test_offset_free_removes_the_offset_of_a_mismatched_plant() -> None:
    # The slow variant's equilibria are not the design model's: the paper's controller
    # settles beside the reference, the offset-free one on it (5 s step, default weights).
    for index in REGIONS:
        region = default_regions()[index]
        plain = step_response(region, Weights.default(), plant="airpath4-lag-slow")
        free = step_response(
            region, Weights.default(), plant="airpath4-lag-slow", offset_free=OffsetFree()
        )
        assert np.max(np.abs(plain.y_norm[-1] - 1.0)) > 0.1
        assert np.max(np.abs(free.y_norm[-1] - 1.0)) < 0.02


def test_every_plant_starts_at_the_start_outputs() -> None:
    # The same step on every plant: y(0) is the start reference, whatever inputs it takes.
    region = default_regions()[9]
    design = step_response(region, Weights.default())
    for plant in ("wahlstrom", "airpath4-lag-slow", "airpath4-lag-fast"):
        other = step_response(region, Weights.default(), plant=plant)
        np.testing.assert_allclose(other.y0, design.y0, rtol=1e-6)


def test_off_is_the_papers_loop_bit_for_bit() -> None:
    region = default_regions()[3]
    a = step_response(region, Weights.default(), plant="wahlstrom")
    b = step_response(region, Weights.default(), plant="wahlstrom", offset_free=None)
    assert np.array_equal(a.y, b.y) and np.array_equal(a.u, b.u)


@pytest.mark.slow
def test_offset_free_cycle_compiled_equals_python_on_a_slice() -> None:
    from mpctune.plant import eudc_profile

    full = eudc_profile()
    n = 1500  # 30 s with region switches

    class Slice:
        t = full.t[:n]
        n_e = full.n_e[:n]
        u_delta = full.u_delta[:n]

    weights = {i: Weights.default() for i in range(12)}
    a = cycle_run(weights, plant="wahlstrom", profile=Slice(), offset_free=OffsetFree())
    b = cycle_run(
        weights, plant="wahlstrom", profile=Slice(), offset_free=OffsetFree(), compiled=False
    )
    assert a.n_switches > 0
    np.testing.assert_allclose(a.y, b.y, rtol=1e-10, atol=0.0)
