"""Property tests: features of arbitrary bounded series are finite, ranged and Lipschitz."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mpctune.features import EXTENDED, step_features

T = np.linspace(0.0, 5.0, 251)
CEILING = 5.0 + EXTENDED.params.failure_penalty


def smooth_series(knots: np.ndarray) -> np.ndarray:
    """A response through random knot values (linear between 11 knots, 0 at t = 0)."""
    return np.interp(T, np.linspace(0.0, 5.0, knots.size + 1), np.concatenate([[0.0], knots]))


knot_arrays = arrays(np.float64, (10,), elements=st.floats(-0.5, 1.8))
seeds = st.integers(0, 2**32 - 1)


@settings(max_examples=40, deadline=None)
@given(k1=knot_arrays, k2=knot_arrays, seed=seeds)
def test_features_are_finite_and_in_range(k1: np.ndarray, k2: np.ndarray, seed: int) -> None:
    rng = np.random.default_rng(seed)
    y = np.column_stack([smooth_series(k1), smooth_series(k2)])
    y += 0.003 * rng.standard_normal(y.shape)
    u = 50.0 + 5.0 * rng.standard_normal((T.size, 3))
    f = step_features(T, y, u=u)
    assert np.all(np.isfinite(f.values)) and np.all(f.values >= 0.0)
    for out in ("y1", "y2"):
        assert f[f"{out}_settling_time"] <= CEILING + 1e-12


@settings(max_examples=40, deadline=None)
@given(k1=knot_arrays, k2=knot_arrays, seed=seeds)
def test_features_move_little_under_a_tiny_perturbation(
    k1: np.ndarray, k2: np.ndarray, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    y = np.column_stack([smooth_series(k1), smooth_series(k2)])
    u = np.full((T.size, 3), 50.0)
    eps = 1e-7
    a = step_features(T, y, u=u)
    b = step_features(T, y + eps * rng.uniform(-1.0, 1.0, y.shape), u=u)
    same_flags = (a.failure.flags if a.failure else ()) == (b.failure.flags if b.failure else ())
    if not (same_flags and (a.failure is None or not any(a.failure.oscillating))):
        return  # a discrete flag changed: the penalty may jump there (documented)
    # Lipschitz bounds: % features ≤ 2·100·ε; settling ≤ T/width·ε plus the drift ramp
    diff = np.abs(a.values - b.values)
    pct = [i for i, unit in enumerate(EXTENDED.units) if unit == "%"]
    assert np.all(diff[pct] <= 300.0 * eps)
    settling = [EXTENDED.index("y1_settling_time"), EXTENDED.index("y2_settling_time")]
    assert np.all(diff[settling] <= 5e4 * eps)
