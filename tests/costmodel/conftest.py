"""Fixtures of the cost-model tests: a hidden cost over generic "badness" features.

The hidden calibrator below is local to these tests, so the cost-model tests do not depend
on the presets of :mod:`mpctune.expert`; the end-to-end test uses those as well.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray

Array = NDArray[np.float64]

N_FEATURES = 6
_WEIGHTS = np.array([1.0, 0.6, 0.35, 0.25, 0.15, 0.05])


@dataclass(frozen=True)
class HiddenCalibrator:
    """grade = 10·exp(−(a·f + 0.4·f0·f1)) + noise, clipped to [0, 10]; features ≥ 0."""

    noise: float = 0.3

    def true_grade(self, F: Array) -> Array:
        s = F @ _WEIGHTS + 0.4 * F[:, 0] * F[:, 1]
        return 10.0 * np.exp(-s)

    def grade(self, F: Array, rng: np.random.Generator) -> Array:
        noisy = self.true_grade(F) + rng.normal(0.0, self.noise, F.shape[0])
        return np.clip(noisy, 0.0, 10.0)

    def prefer(self, Fa: Array, Fb: Array, rng: np.random.Generator) -> NDArray[np.str_]:
        """'a', 'b' or 'tie' (|Δ| < 0.25 grade) from noisy true grades."""
        d = self.true_grade(Fa) - self.true_grade(Fb) + rng.normal(0.0, 0.2, Fa.shape[0])
        return np.where(d > 0.25, "a", np.where(d < -0.25, "b", "tie"))


@pytest.fixture
def calibrator() -> HiddenCalibrator:
    return HiddenCalibrator()


@pytest.fixture
def sample_features() -> Callable[[np.random.Generator, int], Array]:
    """Non-negative features (n, 6), most responses fair, a tail of bad ones."""

    def sample(rng: np.random.Generator, n: int) -> Array:
        return rng.gamma(1.3, 0.45, size=(n, N_FEATURES))

    return sample
