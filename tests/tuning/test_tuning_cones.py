"""Projections onto the PSD / PD cones and spectral boxes."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mpctune.errors import InvalidInputError
from mpctune.tuning import project_pd, project_psd, project_spectrum, symmetrise

matrices = st.integers(1, 5).flatmap(
    lambda n: arrays(np.float64, (n, n), elements=st.floats(-1e3, 1e3, allow_subnormal=False))
)


@settings(max_examples=200, deadline=None)
@given(matrices)
def test_psd_projection_lands_in_the_cone(A: np.ndarray) -> None:
    P = project_psd(A)
    assert np.array_equal(P, P.T)
    assert np.linalg.eigvalsh(P).min() >= 0.0


@settings(max_examples=200, deadline=None)
@given(matrices, st.sampled_from([1e-15, 1e-6, 1e-2, 1.0]))
def test_pd_projection_respects_the_floor(A: np.ndarray, d: float) -> None:
    R = project_pd(A, d)
    assert np.array_equal(R, R.T)
    assert np.linalg.eigvalsh(R).min() >= d


def test_projection_is_the_frobenius_nearest_point() -> None:
    rng = np.random.default_rng(3)
    A = symmetrise(rng.standard_normal((4, 4)))
    lam, V = np.linalg.eigh(A)
    expected = V @ np.diag(np.maximum(lam, 0.0)) @ V.T
    np.testing.assert_allclose(project_psd(A), expected, atol=1e-12)
    # Any other PSD matrix is at least as far away (the cone is convex, projection unique).
    P = project_psd(A)
    for _ in range(50):
        B = project_psd(P + 0.1 * symmetrise(rng.standard_normal((4, 4))))
        assert np.linalg.norm(A - B) >= np.linalg.norm(A - P) - 1e-12


def test_projection_is_idempotent_and_keeps_feasible_points() -> None:
    rng = np.random.default_rng(4)
    G = rng.standard_normal((3, 3))
    R = G @ G.T + 0.5 * np.eye(3)
    np.testing.assert_allclose(project_pd(R, 1e-3), R, rtol=1e-12, atol=1e-12)
    once = project_psd(symmetrise(rng.standard_normal((4, 4))))
    np.testing.assert_allclose(project_psd(once), once, atol=1e-12)


def test_skew_part_is_discarded_and_batches_work() -> None:
    A = np.array([[[1.0, 3.0], [-1.0, 1.0]], [[-2.0, 0.0], [0.0, 5.0]]])
    out = project_spectrum(A, 0.5, 4.0)
    # sym part [[1, 1], [1, 1]]: eigenvalues 0 → 0.5 and 2 kept.
    np.testing.assert_allclose(out[0], [[1.25, 0.75], [0.75, 1.25]], atol=1e-12)
    np.testing.assert_allclose(out[1], np.diag([0.5, 4.0]), atol=1e-12)


def test_bad_arguments_raise_domain_errors() -> None:
    with pytest.raises(InvalidInputError):
        project_pd(np.eye(2), 0.0)
    with pytest.raises(InvalidInputError):
        project_spectrum(np.eye(2), 2.0, 1.0)
    with pytest.raises(InvalidInputError):
        project_psd(np.ones((2, 3)))
    with pytest.raises(InvalidInputError):
        project_psd(np.array([[np.nan, 0.0], [0.0, 1.0]]))
