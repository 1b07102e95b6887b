"""Haar orthogonal matrices (Ozols) and the random symmetric directions built from them."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.errors import InvalidInputError
from mpctune.tuning import haar_orthogonal, random_block_direction, random_symmetric_direction

N_SAMPLES = 20_000


@pytest.fixture(scope="module")
def haar_samples() -> np.ndarray:
    rng = np.random.default_rng(20240601)
    return np.stack([haar_orthogonal(4, rng) for _ in range(N_SAMPLES)])


def test_haar_matrices_are_orthogonal(haar_samples: np.ndarray) -> None:
    gram = np.einsum("kji,kjl->kil", haar_samples, haar_samples)
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(4), gram.shape), atol=1e-12)


def test_haar_moments_match_the_haar_measure(haar_samples: np.ndarray) -> None:
    # Haar on O(n): E[O_ij] = 0, E[O_ij²] = 1/n, E[O_ij⁴] = 3/(n(n+2)),
    # E[tr O] = 0, E[(tr O)²] = 1, E[(tr O)⁴] = 3 (n ≥ 4), P(det = +1) = 1/2.
    n, se = 4, 1.0 / np.sqrt(N_SAMPLES)
    U = haar_samples
    np.testing.assert_allclose(U.mean(axis=0), 0.0, atol=5 * se)
    np.testing.assert_allclose((U**2).mean(axis=0), 1 / n, atol=5 * se * 0.3)
    np.testing.assert_allclose((U**4).mean(axis=0), 3 / (n * (n + 2)), atol=5 * se * 0.25)
    tr = np.trace(U, axis1=1, axis2=2)
    np.testing.assert_allclose(tr.mean(), 0.0, atol=5 * se)
    np.testing.assert_allclose((tr**2).mean(), 1.0, atol=5 * se * 1.5)
    np.testing.assert_allclose((tr**4).mean(), 3.0, atol=5 * se * 6.0)
    det = np.linalg.det(U)
    np.testing.assert_allclose((det > 0).mean(), 0.5, atol=5 * se * 0.5)


def test_without_the_sign_fix_qr_is_not_haar() -> None:
    # The check above must be able to fail: plain numpy QR gives E[tr Q] far from 0.
    rng = np.random.default_rng(1)
    tr = [np.trace(np.linalg.qr(rng.standard_normal((4, 4)))[0]) for _ in range(4000)]
    assert abs(np.mean(tr)) > 10 / np.sqrt(4000)


def test_directions_are_symmetric_gaussian_on_symmetric_matrices() -> None:
    # M = O diag(s) Oᵀ with GOE s: standard Gaussian on Sym(n) in the Frobenius metric, so
    # E[M_ii²] = 1, E[M_ij²] = 1/2, E[M] = 0 and E[⟨G, M⟩ M] = G.
    rng = np.random.default_rng(7)
    n, k = 4, 20_000
    M = np.stack([random_symmetric_direction(n, rng) for _ in range(k)])
    assert np.array_equal(M, np.swapaxes(M, 1, 2))
    se = 1.0 / np.sqrt(k)
    np.testing.assert_allclose(M.mean(axis=0), 0.0, atol=5 * se)
    second = (M**2).mean(axis=0)
    expected = np.where(np.eye(n, dtype=bool), 1.0, 0.5)
    np.testing.assert_allclose(second, expected, atol=5 * se * 1.5)
    G = np.diag([1.0, -2.0, 0.5, 0.0]) + 0.3 * (np.ones((n, n)) - np.eye(n))
    estimate = (np.einsum("kij,ij->k", M, G)[:, None, None] * M).mean(axis=0)
    np.testing.assert_allclose(estimate, G, atol=0.06)


def test_block_directions_have_the_weights_structure() -> None:
    dirs = random_block_direction((4, 4, 3), np.random.default_rng(0))
    assert [d.shape for d in dirs] == [(4, 4), (4, 4), (3, 3)]
    assert all(np.array_equal(d, d.T) for d in dirs)


def test_same_generator_state_same_direction() -> None:
    a = random_symmetric_direction(3, np.random.default_rng(5))
    b = random_symmetric_direction(3, np.random.default_rng(5))
    assert np.array_equal(a, b)


def test_bad_dimension_is_rejected() -> None:
    with pytest.raises(InvalidInputError):
        haar_orthogonal(0, np.random.default_rng(0))
