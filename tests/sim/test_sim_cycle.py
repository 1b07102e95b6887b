"""Switched MPC over the EUDC."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.mpc import Weights
from mpctune.plant import INPUT_LOWER, INPUT_UPPER, FeedforwardMap, default_regions, eudc_profile
from mpctune.sim import cycle_run, tracking_errors


@dataclass(frozen=True)
class _Slice:
    t: np.ndarray
    n_e: np.ndarray
    u_delta: np.ndarray


def _eudc_slice(t0: float, t1: float) -> _Slice:
    p = eudc_profile()
    keep = (p.t >= t0) & (p.t < t1)
    return _Slice(p.t[keep], p.n_e[keep], p.u_delta[keep])


def test_tracking_errors_definition() -> None:
    y = np.array([[100e3, 0.1], [110e3, 0.2]])
    r = np.array([[100e3, 0.1], [100e3, 0.1]])
    tr = tracking_errors(y, r)
    assert_allclose([tr.boost_rms_kpa, tr.boost_max_kpa], [np.sqrt(50.0), 10.0], rtol=1e-12)
    assert_allclose([tr.egr_rms, tr.egr_max], [np.sqrt(0.005), 0.1], rtol=1e-12)


def test_switched_mpc_switches_regions_along_the_eudc() -> None:
    profile = _eudc_slice(20.0, 65.0)  # accelerating through the gears
    run = cycle_run([Weights.default()] * 12, profile=profile)
    regions = default_regions()
    expected = [regions.nearest_index(th) for th in run.theta]
    assert np.array_equal(run.region_index, expected)
    assert run.n_switches >= 8 and len(np.unique(run.region_index)) >= 5
    assert np.all(run.u >= INPUT_LOWER) and np.all(run.u <= INPUT_UPPER)
    # the reference follows the dense map, not the region grid points
    ffm = FeedforwardMap()
    assert_allclose(run.reference[100], ffm.at(run.theta[100])[2], rtol=1e-12)
    assert run.stats.n_failed == 0
    assert run.tracking.boost_rms_kpa < 15.0 and run.tracking.egr_rms < 0.05


def test_compiled_cycle_equals_the_switched_mpc_loop() -> None:
    profile = _eudc_slice(40.0, 52.0)
    w = [Weights(np.eye(4), np.eye(4), 0.02 * np.eye(3))] * 12  # low R: box path in use
    fast = cycle_run(w, profile=profile)
    slow = cycle_run(w, profile=profile, compiled=False)
    assert fast.n_switches >= 2 and fast.stats.n_box > 0
    assert np.array_equal(fast.region_index, slow.region_index)
    assert_allclose(fast.reference, slow.reference, rtol=1e-12, atol=0)
    assert_allclose(fast.u, slow.u, rtol=0, atol=1e-8)
    assert_allclose(fast.y, slow.y, rtol=1e-10)
    assert fast.stats.n_solves == slow.stats.n_solves == len(profile.t)


def test_a_profiles_point_tables_are_computed_once_and_change_no_result() -> None:
    from mpctune.sim import cycle

    profile = _eudc_slice(20.0, 30.0)
    w = [Weights(np.eye(4), 2.0 * np.eye(4), 0.5 * np.eye(3))] * 12
    cycle._POINT_TABLES.clear()
    first = cycle_run(w, profile=profile)
    (tables,) = cycle._POINT_TABLES.values()
    again = cycle_run(w, profile=profile)
    assert list(cycle._POINT_TABLES.values()) == [tables]  # a hit: nothing recomputed
    for name in ("y", "u", "x", "reference", "region_index"):
        assert np.array_equal(getattr(first, name), getattr(again, name))
    again.region_index[:] = -1  # a caller's arrays are its own: the cache is untouched
    assert np.array_equal(cycle_run(w, profile=profile).region_index, first.region_index)
    # Another region set (equal, but another object) or profile gets tables of its own.
    other = dataclasses.replace(default_regions())
    assert np.array_equal(cycle_run(w, profile=profile, regions=other).y, first.y)
    cycle_run(w, profile=_eudc_slice(30.0, 31.0))
    assert len(cycle._POINT_TABLES) == 3
    for k in range(cycle._POINT_TABLES_KEPT + 1):  # only the last few are kept
        cycle_run(w, profile=_eudc_slice(31.0 + k, 32.0 + k))
    assert len(cycle._POINT_TABLES) == cycle._POINT_TABLES_KEPT


def test_cycle_on_the_higher_fidelity_plant() -> None:
    profile = _eudc_slice(40.0, 46.0)
    run = cycle_run([Weights.default()] * 12, plant="wahlstrom", profile=profile)
    assert run.plant == "wahlstrom" and run.n_switches >= 1
    assert np.all(np.isfinite(run.y)) and run.stats.n_failed == 0
    assert run.tracking.boost_rms_kpa < 20.0


@pytest.mark.slow
def test_full_eudc_tracking_on_airpath4() -> None:
    run = cycle_run([Weights.default()] * 12)
    assert run.t.shape == (20001,)
    assert run.n_switches >= 20
    # measured 6.1 kPa / 0.014 with the default tuning; bounds leave room for tuning changes
    assert run.tracking.boost_rms_kpa < 10.0
    assert run.tracking.egr_rms < 0.03
    assert run.stats.n_failed == 0
