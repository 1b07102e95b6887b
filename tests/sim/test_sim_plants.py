"""The compiled closed loop on every plant of a plant set (AirPath4, WE)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.mpc import RegionController, Weights
from mpctune.plant import RegionSet, default_regions
from mpctune.plant.plantset import NAMED_PLANTS, PlantSpec
from mpctune.sim import TS, step_response
from mpctune.sim.loop import run_compiled_loop
from mpctune.sim.plants import (
    PLANT_AIRPATH4,
    compiled_plant,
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


def test_runs_are_deterministic(regions: RegionSet) -> None:
    for plant in ("wahlstrom",):
        a = step_response(regions[2], CHATTER, plant=plant)
        b = step_response(regions[2], CHATTER, plant=plant)
        assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)


def test_unknown_plants_are_refused(regions: RegionSet) -> None:
    with pytest.raises(InvalidInputError):
        step_response(regions[0], DEFAULT, plant="diesel")
    with pytest.raises(InvalidInputError):
        step_response(regions[0], DEFAULT, plant=3)  # type: ignore[arg-type]
