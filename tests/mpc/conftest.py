"""Random stable discrete LTI regions (4 states, 3 inputs) for controller tests."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from mpctune.mpc import SCALING


@dataclass(frozen=True, eq=False)
class LtiModel:
    """Physical-unit discrete model ``δx⁺ = A δx + B δu``."""

    A: np.ndarray
    B: np.ndarray


@dataclass(frozen=True, eq=False)
class LtiRegion:
    """Stand-in for ``mpctune.plant.Region`` built on a random stable model."""

    index: int
    theta: np.ndarray
    reference: np.ndarray
    x_ss: np.ndarray
    u_ss: np.ndarray
    model: LtiModel


def make_lti_region(rng: np.random.Generator, index: int = 0) -> LtiRegion:
    """Stable A (eigenvalues 0.5–0.97, real), B with unit-order gain in scaled units."""
    V = rng.standard_normal((4, 4)) + 2.0 * np.eye(4)
    A_s = V @ np.diag(rng.uniform(0.5, 0.97, 4)) @ np.linalg.inv(V)
    B_s = 0.3 * rng.standard_normal((4, 3))
    sx, su = SCALING.state, SCALING.input
    A = A_s * sx[:, None] / sx[None, :]
    B = B_s * sx[:, None] / su[None, :]
    x_ss = np.array([150.0e3, 170.0e3, 0.2, 0.1])
    return LtiRegion(
        index=index,
        theta=np.array([1000.0 + 400.0 * index, 80.0]),
        reference=x_ss[[0, 3]].copy(),
        x_ss=x_ss,
        u_ss=np.array([60.0, 40.0, 55.0]),
        model=LtiModel(A, B),
    )


def simulate_lti(
    region: LtiRegion, step: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Closed loop of ``step`` (state → input) on the region's own linear model."""
    xs, us = np.zeros((n + 1, 4)), np.zeros((n, 3))
    xs[0] = x0
    A, B = region.model.A, region.model.B
    for k in range(n):
        us[k] = step(xs[k])
        xs[k + 1] = region.x_ss + A @ (xs[k] - region.x_ss) + B @ (us[k] - region.u_ss)
    return xs, us


@pytest.fixture
def lti_region() -> LtiRegion:
    return make_lti_region(np.random.default_rng(12345))
