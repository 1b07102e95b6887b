"""The settling band the plots draw is the one the settling-time feature measured against."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.features import EXTENDED, step_features
from mpctune.features.measures import running_median
from mpctune.features.settling import settling_bands

T = np.linspace(0.0, 5.0, 251)


def _levelling_off(final: float, tau: float) -> np.ndarray:
    """Second-order-ish approach to ``final`` (not to the reference 1) with a small overshoot."""
    y = final * (1.0 - np.exp(-T / tau) * (np.cos(3.0 * T) + 0.3 * np.sin(3.0 * T)))
    return np.column_stack([y, 1.0 - np.exp(-T / (0.7 * tau))])


def test_band_is_centred_on_the_final_value_not_the_reference() -> None:
    y = _levelling_off(0.89, 0.5)
    boost, egr = settling_bands(T, y, EXTENDED.params)
    assert_allclose(boost.centre, np.mean(y[-25:, 0]), rtol=0, atol=1e-12)
    assert abs(boost.centre - 0.89) < 1e-3
    assert boost.half_width == EXTENDED.params.band
    assert_allclose(boost.steady_state_error, 11.0, atol=0.1)  # % of the step
    assert abs(egr.centre - 1.0) < 1e-3 and egr.steady_state_error == 0.0
    assert boost.tail_start == pytest.approx(T[-25])


@pytest.mark.parametrize(("final", "tau"), [(0.89, 0.5), (1.0, 0.3), (1.04, 0.8)])
def test_features_and_band_agree(final: float, tau: float) -> None:
    """After the settling time the deviation stays in the band; the sse is the band's."""
    y = _levelling_off(final, tau)
    f = step_features(T, y, u=np.full((T.size, 3), 50.0))  # inputs mid-range: no stall
    bands = settling_bands(T, y, EXTENDED.params)
    for j, band in enumerate(bands):
        name = band.output
        assert f[f"{name}_steady_state_error"] == pytest.approx(band.steady_state_error, abs=1e-12)
        ts = f[f"{name}_settling_time"]
        deviation = np.abs(running_median(y[:, j] - band.centre, EXTENDED.params.median_window))
        after = ts + 0.02 < T  # one sample past the interpolated crossing
        assert np.all(deviation[after] <= band.half_width + 1e-9)
        assert f.failure is None and ts < T[-1]
        if ts > 0.1:  # just before settling it is outside the band
            before = (ts > T) & (ts - 0.1 < T)
            assert np.max(deviation[before]) > band.half_width - EXTENDED.params.tolerance


def test_bad_shapes_are_rejected() -> None:
    for y in (np.zeros(T.size), np.zeros((T.size - 1, 2)), np.zeros((T.size, 0))):
        with pytest.raises(InvalidInputError):
            settling_bands(T, y, EXTENDED.params)


def test_one_output_at_a_time_is_accepted() -> None:
    # The synthesis fits one output's shape at a time with the same definition.
    y = np.column_stack([1.0 - np.exp(-T / 0.3)] * 2)
    both = settling_bands(T, y, EXTENDED.params)
    one = settling_bands(T, y[:, :1], EXTENDED.params)
    assert len(one) == 1 and one[0] == both[0]
