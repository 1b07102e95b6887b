"""Random search directions for the gradient-free tuner.

The random oracle of the paper (App. C) probes the cost along random symmetric matrices
``M = O diag(s) Oᵀ`` whose eigenvector factor ``O`` is a Haar-random orthogonal matrix built
by Ozols' method (:func:`mpctune.mpc.weights.haar_orthogonal`, shared with the random
initial weights).

The spectrum ``s`` is drawn as the eigenvalues of a Gaussian orthogonal ensemble (GOE) matrix
scaled so that, together with the independent Haar ``O``, ``M`` is exactly the standard
Gaussian on the space of symmetric matrices with the Frobenius inner product: ``E[⟨G, M⟩ M]
= G`` for every symmetric ``G``.  That is Nesterov–Spokoiny's ``u ~ N(0, B⁻¹)`` with
``B = I``, so the oracle is an unbiased estimate of the smoothed gradient; i.i.d. Gaussian
eigenvalues instead would weight the trace direction ``(n + 2)/2`` times more than the others.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mpctune.mpc.weights import check_dimension, haar_orthogonal

FloatArray = NDArray[np.float64]


def goe_spectrum(n: int, rng: np.random.Generator) -> FloatArray:
    """Eigenvalues of a standard Gaussian symmetric matrix (Frobenius-normalised GOE).

    Parameters
    ----------
    n : int
        Dimension.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    ndarray, shape (n,)
        Eigenvalues (ascending) of ``G`` with ``G_ii ~ N(0, 1)``, ``G_ij ~ N(0, 1/2)``.
    """
    check_dimension(n)
    A = rng.standard_normal((n, n))
    return np.asarray(np.linalg.eigvalsh(0.5 * (A + A.T)), dtype=np.float64)


def random_symmetric_direction(n: int, rng: np.random.Generator) -> FloatArray:
    """Draw a random symmetric direction ``M = O diag(s) Oᵀ``.

    ``O`` is Haar (:func:`haar_orthogonal`) and ``s`` a GOE spectrum
    (:func:`goe_spectrum`), independent, so ``M`` is the standard Gaussian on symmetric
    ``n × n`` matrices: ``E[M] = 0``, ``E[‖M‖_F²] = n(n + 1)/2``.

    Parameters
    ----------
    n : int
        Dimension.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    ndarray, shape (n, n)
        A symmetric matrix.

    Examples
    --------
    >>> M = random_symmetric_direction(4, np.random.default_rng(1))
    >>> bool(np.array_equal(M, M.T))
    True
    """
    U = haar_orthogonal(n, rng)
    s = goe_spectrum(n, rng)
    M = (U * s[None, :]) @ U.T
    return np.asarray(0.5 * (M + M.T), dtype=np.float64)


def random_block_direction(
    sizes: tuple[int, ...], rng: np.random.Generator
) -> tuple[FloatArray, ...]:
    """One random symmetric direction per block, e.g. ``(M_P, M_Q, M_R)`` for sizes (4, 4, 3).

    Parameters
    ----------
    sizes : tuple of int
        Block dimensions.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    tuple of ndarray, shapes (n_b, n_b)
        Independent directions from :func:`random_symmetric_direction`.
    """
    return tuple(random_symmetric_direction(n, rng) for n in sizes)
