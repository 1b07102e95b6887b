"""Projections of symmetric matrices onto spectral cones by eigenvalue clipping.

The tuner keeps every iterate feasible by projecting onto the set of symmetric matrices whose
eigenvalues lie in ``[lower, upper]`` — the positive semidefinite cone (``lower = 0``), the
positive definite cone ``{λ ≥ d}`` (``lower = d > 0``) or a spectral box.  The projection in
the Frobenius norm is: symmetrise, eigendecompose, clip the eigenvalues, reassemble (paper,
App. C, footnote).  All functions act on the last two axes, so batches ``(..., n, n)`` work.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError

FloatArray = NDArray[np.float64]

# How many ulps of the spectral radius a reassembled matrix may miss its eigenvalue floor by
# before the projection adds a compensating shift (see ``project_spectrum``).
_FLOOR_GUARD_ULPS = 8.0


def symmetrise(A: FloatArray) -> FloatArray:
    """Return the symmetric part ``(A + Aᵀ)/2`` of a square matrix or batch of them.

    Parameters
    ----------
    A : ndarray, shape (..., n, n)
        Square matrices.

    Returns
    -------
    ndarray, shape (..., n, n)
        Exactly symmetric matrices.

    Examples
    --------
    >>> symmetrise(np.array([[1.0, 2.0], [0.0, 1.0]]))
    array([[1., 1.],
           [1., 1.]])
    """
    A = _as_square(A)
    return 0.5 * (A + np.swapaxes(A, -1, -2))


def project_spectrum(A: FloatArray, lower: float = 0.0, upper: float = float("inf")) -> FloatArray:
    """Project onto the symmetric matrices with eigenvalues in ``[lower, upper]``.

    The result is exactly symmetric and its eigenvalues as computed by
    :func:`numpy.linalg.eigvalsh` are ``≥ lower``: reassembling ``V diag(λ) Vᵀ`` in floating
    point can miss the floor by a few ulps of ``‖A‖``, so such a miss is corrected by a shift
    of the identity of that size (far below any tolerance that matters to a controller).

    Parameters
    ----------
    A : ndarray, shape (..., n, n)
        Square matrices; the skew part is discarded.
    lower : float
        Eigenvalue floor (0 for the PSD cone, ``d > 0`` for the PD cone).
    upper : float
        Eigenvalue ceiling (``inf`` for a cone).

    Returns
    -------
    ndarray, shape (..., n, n)
        The Frobenius-nearest matrices in the set.

    Raises
    ------
    InvalidInputError
        If ``lower > upper`` or ``A`` is not finite.
    """
    if not lower <= upper:
        raise InvalidInputError(f"empty spectral set: lower={lower} > upper={upper}")
    S = symmetrise(A)
    if not np.all(np.isfinite(S)):
        raise InvalidInputError("cannot project a matrix with non-finite entries")
    lam, V = np.linalg.eigh(S)
    lam = np.clip(lam, lower, upper)
    out = symmetrise((V * lam[..., None, :]) @ np.swapaxes(V, -1, -2))
    return _enforce_floor(out, lower, np.max(np.abs(lam), axis=-1))


def project_psd(A: FloatArray) -> FloatArray:
    """Project onto the positive semidefinite cone (eigenvalues clipped at 0).

    Parameters
    ----------
    A : ndarray, shape (..., n, n)
        Square matrices.

    Returns
    -------
    ndarray, shape (..., n, n)
        Symmetric matrices with eigenvalues ≥ 0.

    Examples
    --------
    >>> project_psd(np.diag([2.0, -1.0]))
    array([[2., 0.],
           [0., 0.]])
    """
    return project_spectrum(A, 0.0)


def project_pd(A: FloatArray, d: float = 1e-15) -> FloatArray:
    """Project onto the positive definite cone ``{λ ≥ d}`` (eigenvalues clipped at ``d``).

    Parameters
    ----------
    A : ndarray, shape (..., n, n)
        Square matrices.
    d : float
        Eigenvalue floor, ``d > 0`` (the paper uses ``1e-15``).

    Returns
    -------
    ndarray, shape (..., n, n)
        Symmetric matrices with eigenvalues ≥ ``d``.

    Raises
    ------
    InvalidInputError
        If ``d ≤ 0``.

    Examples
    --------
    >>> project_pd(np.diag([2.0, -1.0]), d=0.5)
    array([[2. , 0. ],
           [0. , 0.5]])
    """
    if not d > 0.0:
        raise InvalidInputError(f"the PD floor d must be positive, got {d}")
    return project_spectrum(A, d)


def _enforce_floor(S: FloatArray, lower: float, scale: FloatArray) -> FloatArray:
    lam_min = np.linalg.eigvalsh(S)[..., 0]
    deficit = lower - lam_min
    if np.all(deficit <= 0.0):
        return S
    guard = _FLOOR_GUARD_ULPS * np.finfo(np.float64).eps * np.maximum(scale, abs(lower))
    shift = np.where(deficit > 0.0, deficit + guard, 0.0)
    n = S.shape[-1]
    return S + shift[..., None, None] * np.eye(n)


def _as_square(A: FloatArray) -> FloatArray:
    A = np.asarray(A, dtype=np.float64)
    if A.ndim < 2 or A.shape[-1] != A.shape[-2]:
        raise InvalidInputError(f"expected square matrices (..., n, n), got shape {A.shape}")
    return A
