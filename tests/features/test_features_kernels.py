"""The compiled loops against plain numpy references."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.lib.stride_tricks import sliding_window_view
from numpy.testing import assert_allclose

from mpctune.features.measures import lobe_amplitudes, running_median, settling_time


@pytest.mark.parametrize("window", [1, 3, 9, 15])
def test_running_median_matches_numpy(window: int) -> None:
    x = np.random.default_rng(window).normal(size=(60, 3))
    half = window // 2
    padded = np.pad(x, ((half, half), (0, 0)), mode="reflect")
    ref = np.median(sliding_window_view(padded, window, axis=0), axis=-1)
    assert_allclose(running_median(x, window), ref, rtol=0, atol=0)
    assert_allclose(running_median(x[:, 0], window), ref[:, 0], rtol=0, atol=0)


def test_lobe_amplitudes() -> None:
    e = np.array([0.1, 0.3, 0.0, 0.2, -0.1, -0.5, 0.0, -0.2, 0.4, 0.1])
    assert_allclose(lobe_amplitudes(e), [0.3, 0.5, 0.4])
    assert_allclose(lobe_amplitudes(np.zeros(4)), [0.0])


def test_settling_time_against_a_dense_evaluation() -> None:
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 5.0, 251)
    for _ in range(20):
        d = np.abs(np.cumsum(rng.normal(0.0, 0.004, t.size))) + 0.02 * np.exp(-t)
        # max of t·φ(d(t)) over the linear interpolant, evaluated densely
        s = np.linspace(0.0, 1.0, 2001)[:, None]
        tt = t[:-1] + s * np.diff(t)
        dd = d[:-1] + s * np.diff(d)
        dense = np.max(tt * np.clip((dd - 0.01 + 0.002) / 0.002, 0.0, 1.0))
        got = settling_time(t, d, 0.01, 0.002)
        assert dense - 1e-9 <= got <= dense + 1e-3
