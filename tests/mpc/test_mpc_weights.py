"""Weights validation, the 26-vector and random draws."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import WeightsError
from mpctune.mpc import N_PARAMETERS, WeightRanges, Weights, random_weights


def test_default_is_identity() -> None:
    w = Weights.default()
    assert_allclose(w.P, np.eye(4), atol=0)
    assert_allclose(w.R, np.eye(3), atol=0)


def test_vector_and_dict_roundtrip() -> None:
    w = random_weights(np.random.default_rng(0))
    v = w.to_vector()
    assert v.shape == (N_PARAMETERS,) == (26,)
    assert Weights.from_vector(v) == w
    assert Weights.from_dict(w.to_dict()) == w
    # first entries are P's upper triangle row-major
    assert_allclose(v[:4], w.P[0], rtol=0, atol=0)


@pytest.mark.parametrize(
    ("P", "Q", "R", "match"),
    [
        (np.eye(4), np.eye(4), np.diag([1.0, 1.0, 0.0]), "R must be positive definite"),
        (np.diag([1, 1, 1, -1e-3]), np.eye(4), np.eye(3), "P must be positive semi-definite"),
        (np.eye(4), np.triu(np.ones((4, 4))), np.eye(3), "Q is not symmetric"),
        (np.eye(3), np.eye(4), np.eye(3), r"P must have shape \(4, 4\)"),
        (np.eye(4), np.full((4, 4), np.nan), np.eye(3), "non-finite"),
    ],
)
def test_invalid_weights_are_refused(
    P: np.ndarray, Q: np.ndarray, R: np.ndarray, match: str
) -> None:
    with pytest.raises(WeightsError, match=match):
        Weights(P, Q, R)


def test_psd_allows_zero_eigenvalue_and_rounding_asymmetry() -> None:
    Q = np.diag([1.0, 0.0, 1.0, 0.0])
    Q[0, 1] = 1e-13  # rounding-level asymmetry is symmetrised
    w = Weights(np.zeros((4, 4)), Q, np.eye(3))
    assert_allclose(w.Q, w.Q.T, atol=0)


def test_weights_are_read_only() -> None:
    w = Weights.default()
    with pytest.raises(ValueError):
        w.P[0, 0] = 2.0


def test_random_weights_ranges_and_reproducibility() -> None:
    ranges = WeightRanges(p=(0.5, 2.0), q=(0.1, 10.0), r=(0.01, 0.1))
    draws = [random_weights(np.random.default_rng(s), ranges=ranges) for s in range(50)]
    for w in draws:
        eig_r = np.linalg.eigvalsh(w.R)
        eig_p = np.linalg.eigvalsh(w.P)
        assert eig_r[0] >= 0.01 * (1 - 1e-9) and eig_r[-1] <= 0.1 * (1 + 1e-9)
        assert eig_p[0] >= 0.5 * (1 - 1e-9) and eig_p[-1] <= 2.0 * (1 + 1e-9)
    again = random_weights(np.random.default_rng(7), ranges=ranges)
    assert again == draws[7]
    assert draws[0] != draws[1]
    # eigenvectors are not axis-aligned: off-diagonal mass is present
    assert np.max(np.abs(draws[0].Q - np.diag(np.diag(draws[0].Q)))) > 1e-3


def test_ranges_refuse_r_below_floor() -> None:
    with pytest.raises(WeightsError):
        WeightRanges(r=(1e-3, 1.0))
