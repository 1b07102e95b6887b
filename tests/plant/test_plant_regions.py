"""Operating regions, the nearest-region rule and the reference map."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.plant import (
    ReferenceMap,
    build_regions,
    default_reference_map,
    default_regions,
    steady_state,
    u_nominal,
)


def test_twelve_regions_on_the_spec_grid_speed_major():
    regions = default_regions()
    assert len(regions) == 12
    assert_allclose(regions[0].theta, (1000, 40))
    assert_allclose(regions[3].theta, (1000, 160))
    assert_allclose(regions[4].theta, (1400, 40))
    assert_allclose(regions[11].theta, (1800, 160))
    for k, region in enumerate(regions):
        assert region.index == k
        assert region.model.Ts == pytest.approx(0.02)
        assert region.model.A.shape == (4, 4) and region.model.B.shape == (4, 3)
        assert np.all(np.abs(region.model.poles) < 1.0)  # every region is open-loop stable


@pytest.mark.parametrize(
    ("theta", "index"),
    [
        ((1000, 40), 0),
        ((1190, 59), 0),
        ((1210, 59), 4),
        ((1200, 60), 0),  # tie in speed and fuel → lower speed, lower fuel
        ((1200, 100), 1),
        ((1600, 140), 6),
        ((2000, 250), 11),
        ((500, 1), 0),
        ((1800, 100), 9),  # tie in fuel only → lower fuel
        ((1600, 120), 6),  # tie in speed only → lower speed
    ],
)
def test_nearest_region_rule_and_tie_breaking(theta, index):
    assert default_regions().nearest_index(theta) == index
    assert default_regions().nearest(theta).index == index


def test_nearest_region_agrees_with_brute_force_on_random_points():
    rng = np.random.default_rng(7)
    regions = default_regions()
    grid = [(n, f) for n in (1000, 1400, 1800) for f in (40, 80, 120, 160)]
    for n_e, u_delta in zip(rng.uniform(500, 2000, 200), rng.uniform(1, 250, 200), strict=True):
        dist = [((n_e - n) / 400) ** 2 + ((u_delta - f) / 40) ** 2 for n, f in grid]
        assert regions.nearest_index((n_e, u_delta)) == int(np.argmin(dist))


def test_packaged_reference_map_is_steady_state_at_nominal_inputs():
    ref_map = default_reference_map()
    for theta in [(1000, 40), (1800, 120), (575, 13.45), (2000, 250)]:
        ss = steady_state(None, u_nominal(theta), theta)
        assert_allclose(ref_map.at(theta), ss.y, rtol=1e-7, atol=1e-9)


def test_reference_map_interpolates_bilinearly_and_round_trips(tmp_path):
    ref_map = ReferenceMap(
        np.array([1000.0, 2000.0]),
        np.array([10.0, 110.0]),
        np.array([[1e5, 2e5], [3e5, 4e5]]),
        np.array([[0.1, 0.2], [0.3, 0.4]]),
    )
    assert_allclose(ref_map.at((1500, 60)), (2.5e5, 0.25))
    assert_allclose(ref_map.at((500, 1)), (1e5, 0.1))  # clamped to the table
    ref_map.save(tmp_path / "map.json")
    again = ReferenceMap.load(tmp_path / "map.json")
    assert again.fingerprint() == ref_map.fingerprint()
    with pytest.raises(InvalidInputError, match="increasing"):
        ReferenceMap(ref_map.n_e[::-1], ref_map.u_delta, ref_map.p_im, ref_map.F_egr)


def test_user_reference_map_overrides_the_default():
    base = default_reference_map()
    shifted = ReferenceMap(base.n_e, base.u_delta, base.p_im + 4e3, base.F_egr - 0.01)
    regions = build_regions(shifted)
    default = default_regions()
    for mine, ref in zip(regions, default, strict=True):
        assert_allclose(mine.reference, ref.reference + np.array([4e3, -0.01]), rtol=1e-9)
        assert not np.allclose(mine.u_ss, ref.u_ss, atol=0.1)
