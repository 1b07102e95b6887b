"""Dense feedforward maps: interpolation, agreement with the regions, caching."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.plant import (
    AirPath4,
    FeedforwardMap,
    ReferenceMap,
    default_reference_map,
    default_regions,
    feedforward,
    feedforward_map,
    interpolate_kernel,
)
from mpctune.plant import ffmap as ffmap_module
from mpctune.plant.steady import scaled_rates


@pytest.fixture(scope="module")
def dense(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("MPCTUNE_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))
    yield feedforward_map()
    mp.undo()


def test_default_constructor_is_the_default_dense_map(dense):
    assert_allclose(FeedforwardMap().u_r, dense.u_r)


def test_dense_map_covers_the_envelope_and_contains_the_region_lines(dense):
    assert dense.n_e[0] == 500 and dense.n_e[-1] == 2000
    assert dense.u_delta[0] == 1 and dense.u_delta[-1] == 250
    assert dense.x_r.shape == (dense.n_e.size, dense.u_delta.size, 4)
    assert {1000.0, 1400.0, 1800.0} <= set(dense.n_e.tolist())
    assert {40.0, 80.0, 120.0, 160.0} <= set(dense.u_delta.tolist())


def test_map_reproduces_region_feedforward_at_grid_points(dense):
    for region in default_regions():
        x_r, u_r, r = dense.at(region.theta)
        assert_allclose(x_r, region.x_ss, rtol=1e-9)
        assert_allclose(u_r, region.u_ss, atol=1e-6)
        assert_allclose(r, region.reference, rtol=1e-9)


def test_between_grid_points_the_map_is_close_to_the_exact_feedforward(dense):
    plant = AirPath4()
    for theta in [(1234.0, 77.0), (1650.0, 190.0), (800.0, 30.0)]:
        x_r, u_r, r = dense.at(theta)
        exact = feedforward(r, theta, plant=plant)
        assert_allclose(u_r, exact.u, atol=1.0)  # % open
        assert_allclose(x_r[[1, 2]], exact.x[[1, 2]], rtol=0.02)
        # The interpolated point is nearly an equilibrium (scaled residual, kg/s-equivalent).
        assert np.max(np.abs(scaled_rates(plant, x_r, u_r, np.array(theta)))) < 5e-3


def test_compiled_interpolation_equals_python(dense):
    table = dense.table
    for theta in [(1234.0, 77.0), (500.0, 1.0), (2000.0, 250.0), (1400.0, 80.0)]:
        x_r, u_r, r = dense.at(theta)
        assert_allclose(
            interpolate_kernel(dense.n_e, dense.u_delta, table, *theta),
            np.concatenate([x_r, u_r, r]),
            rtol=1e-12,
        )


def test_map_is_cached_in_memory_and_on_disk(tmp_path, monkeypatch):
    monkeypatch.setenv("MPCTUNE_CACHE_DIR", str(tmp_path))
    base = default_reference_map()
    ref_map = ReferenceMap(base.n_e, base.u_delta, base.p_im, base.F_egr * 0.95)
    first = feedforward_map(ref_map, n_speed=2, n_fuel=2)
    files = list(tmp_path.glob("ffmap-*.npz"))
    assert len(files) == 1
    assert feedforward_map(ref_map, n_speed=2, n_fuel=2).tables is first.tables  # memory hit
    ffmap_module._MEMORY.clear()
    calls = []
    monkeypatch.setattr(ffmap_module, "compute_feedforward_tables", lambda *a, **k: calls.append(1))
    again = feedforward_map(ref_map, n_speed=2, n_fuel=2)  # disk hit, no recomputation
    assert not calls
    assert_allclose(again.u_r, first.u_r)
    assert isinstance(FeedforwardMap.load(files[0]), FeedforwardMap)
    # Another reference map is another key.
    other = ReferenceMap(base.n_e, base.u_delta, base.p_im, base.F_egr * 0.97)
    ffmap_module._MEMORY.clear()
    monkeypatch.undo()
    monkeypatch.setenv("MPCTUNE_CACHE_DIR", str(tmp_path))
    feedforward_map(other, n_speed=2, n_fuel=2)
    assert len(list(tmp_path.glob("ffmap-*.npz"))) == 2
