"""MPC tuning weights (P, Q, R): validation, the 26-parameter vector, random draws.

The cost of the condensed QP is ``‖x̃_N‖_P + Σ_{i<N} (‖x̃_i‖_Q + ‖ũ_i‖_R)`` in the scaled
deviation coordinates of :data:`mpctune.mpc.scaling.SCALING`, so the weights are
dimensionless.  P, Q must be symmetric positive semi-definite, R symmetric positive definite.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError, WeightsError

N_STATES = 4
N_INPUTS = 3
_TRI_X = np.triu_indices(N_STATES)
_TRI_U = np.triu_indices(N_INPUTS)
#: Number of free parameters: upper triangles of P (10), Q (10) and R (6).
N_PARAMETERS = 2 * len(_TRI_X[0]) + len(_TRI_U[0])

# Relative tolerances: asymmetry up to 1e-9 of the largest entry is rounding, and
# eigenvalues down to -1e-10 of the largest one count as zero (PSD up to rounding).
_SYMMETRY_RTOL = 1e-9
_PSD_RTOL = 1e-10

FloatArray = NDArray[np.float64]


def _as_matrix(name: str, value: ArrayLike, n: int) -> FloatArray:
    """Return ``value`` as a finite, symmetric ``(n, n)`` float array (exactly symmetrised)."""
    m = np.array(value, dtype=np.float64)
    if m.shape != (n, n):
        raise WeightsError(f"{name} must have shape ({n}, {n}), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise WeightsError(f"{name} has non-finite entries")
    scale = max(1.0, float(np.max(np.abs(m))))
    asym = float(np.max(np.abs(m - m.T)))
    if asym > _SYMMETRY_RTOL * scale:
        raise WeightsError(f"{name} is not symmetric (max |{name} - {name}ᵀ| = {asym:.3g})")
    m = 0.5 * (m + m.T)
    m.setflags(write=False)
    return m


def _check_definiteness(name: str, m: FloatArray, *, strict: bool) -> None:
    eig = np.linalg.eigvalsh(m)
    floor = -_PSD_RTOL * max(1.0, float(np.max(np.abs(eig))))
    if strict and eig[0] <= 0.0:
        raise WeightsError(
            f"{name} must be positive definite; its smallest eigenvalue is {eig[0]:.3g}"
        )
    if not strict and eig[0] < floor:
        raise WeightsError(
            f"{name} must be positive semi-definite; its smallest eigenvalue is {eig[0]:.3g}"
        )


@dataclass(frozen=True, eq=False)
class Weights:
    """Validated MPC weights.

    Parameters
    ----------
    P : array_like, shape (4, 4)
        Terminal state weight, symmetric positive semi-definite (dimensionless, scaled states).
    Q : array_like, shape (4, 4)
        Stage state weight, symmetric positive semi-definite.
    R : array_like, shape (3, 3)
        Stage input weight, symmetric positive definite.

    Raises
    ------
    WeightsError
        On a wrong shape, non-finite entries, asymmetry beyond rounding or wrong definiteness.

    Examples
    --------
    >>> w = Weights.default()
    >>> w.to_vector().shape
    (26,)
    >>> Weights.from_vector(w.to_vector()).R[0, 0]
    np.float64(1.0)
    """

    P: FloatArray
    Q: FloatArray
    R: FloatArray

    def __post_init__(self) -> None:
        P = _as_matrix("P", self.P, N_STATES)
        Q = _as_matrix("Q", self.Q, N_STATES)
        R = _as_matrix("R", self.R, N_INPUTS)
        _check_definiteness("P", P, strict=False)
        _check_definiteness("Q", Q, strict=False)
        _check_definiteness("R", R, strict=True)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "Q", Q)
        object.__setattr__(self, "R", R)

    @classmethod
    def default(cls) -> Weights:
        """The spec's default tuning P = Q = I₄, R = I₃."""
        return cls(np.eye(N_STATES), np.eye(N_STATES), np.eye(N_INPUTS))

    def to_vector(self) -> FloatArray:
        """The 26 free parameters: upper triangles (row-major) of P, Q, then R.

        Returns
        -------
        ndarray, shape (26,)
        """
        return np.concatenate([self.P[_TRI_X], self.Q[_TRI_X], self.R[_TRI_U]])

    @classmethod
    def from_vector(cls, vector: ArrayLike) -> Weights:
        """Inverse of :meth:`to_vector` (validates the resulting matrices).

        Parameters
        ----------
        vector : array_like, shape (26,)
        """
        v = np.asarray(vector, dtype=np.float64)
        if v.shape != (N_PARAMETERS,):
            raise WeightsError(f"weight vector must have shape ({N_PARAMETERS},), got {v.shape}")
        nx = len(_TRI_X[0])
        return cls(
            _symmetric_from_triangle(v[:nx], N_STATES),
            _symmetric_from_triangle(v[nx : 2 * nx], N_STATES),
            _symmetric_from_triangle(v[2 * nx :], N_INPUTS),
        )

    def to_dict(self) -> dict[str, list[list[float]]]:
        """JSON-ready ``{"P": [[...]], "Q": [[...]], "R": [[...]]}``."""
        return {"P": self.P.tolist(), "Q": self.Q.tolist(), "R": self.R.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Weights:
        """Inverse of :meth:`to_dict`."""
        missing = {"P", "Q", "R"} - set(data)
        if missing:
            raise WeightsError(f"weights mapping lacks {sorted(missing)}")
        return cls(data["P"], data["Q"], data["R"])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Weights):
            return NotImplemented
        return bool(
            np.array_equal(self.P, other.P)
            and np.array_equal(self.Q, other.Q)
            and np.array_equal(self.R, other.R)
        )

    def __hash__(self) -> int:
        return hash(self.to_vector().tobytes())

    def __repr__(self) -> str:
        def eig(m: FloatArray) -> str:
            return ", ".join(f"{e:.3g}" for e in np.linalg.eigvalsh(m))

        return f"Weights(eig P=[{eig(self.P)}], eig Q=[{eig(self.Q)}], eig R=[{eig(self.R)}])"


def _symmetric_from_triangle(values: FloatArray, n: int) -> FloatArray:
    m = np.zeros((n, n))
    m[np.triu_indices(n)] = values
    return m + np.triu(m, 1).T


@dataclass(frozen=True)
class WeightRanges:
    """Eigenvalue ranges of :func:`random_weights` (log-uniform on each interval).

    Parameters
    ----------
    p, q : tuple of float
        ``(low, high)`` for the eigenvalues of P and Q, ``0 < low ≤ high``.
        Default (0.1, 10): a decade either side of the default tuning.
    r : tuple of float
        ``(low, high)`` for the eigenvalues of R; ``low ≥ 0.01`` (the spec's floor
        λ_min(R) ≥ 0.01; smaller R gives limit cycles on the input bounds).
        Default (0.01, 10).
    """

    p: tuple[float, float] = (0.1, 10.0)
    q: tuple[float, float] = (0.1, 10.0)
    r: tuple[float, float] = (0.01, 10.0)

    def __post_init__(self) -> None:
        for name, (lo, hi) in (("p", self.p), ("q", self.q), ("r", self.r)):
            if not (0.0 < lo <= hi and np.isfinite(hi)):
                raise WeightsError(f"range {name} must satisfy 0 < low <= high, got {(lo, hi)}")
        if self.r[0] < R_EIGENVALUE_FLOOR:
            raise WeightsError(f"λ_min(R) range must start at >= {R_EIGENVALUE_FLOOR}")


#: Lower bound on the eigenvalues of random R draws.
R_EIGENVALUE_FLOOR = 0.01


def check_dimension(n: int) -> None:
    """Raise InvalidInputError unless ``n`` is a positive integer (a matrix dimension)."""
    if int(n) != n or n < 1:
        raise InvalidInputError(f"matrix dimension must be a positive integer, got {n}")


def haar_orthogonal(n: int, rng: np.random.Generator) -> FloatArray:
    """Draw an orthogonal matrix from the Haar measure on O(n) (Ozols' construction).

    QR of a standard Gaussian matrix, with the signs of ``R``'s diagonal moved into ``Q``
    (Householder QR leaves them arbitrary; fixing them makes ``Q`` Haar distributed).

    Parameters
    ----------
    n : int
        Dimension, ``n ≥ 1``.
    rng : numpy.random.Generator
        Source of randomness.

    Returns
    -------
    ndarray, shape (n, n)
        ``O`` with ``OᵀO = I``.

    Examples
    --------
    >>> O = haar_orthogonal(3, np.random.default_rng(0))
    >>> bool(np.allclose(O.T @ O, np.eye(3)))
    True
    """
    check_dimension(n)
    q, r = np.linalg.qr(rng.standard_normal((n, n)))
    signs = np.sign(np.diag(r))
    signs[signs == 0.0] = 1.0
    return np.asarray(q * signs[None, :], dtype=np.float64)


def _random_spd(rng: np.random.Generator, n: int, bounds: tuple[float, float]) -> FloatArray:
    lo, hi = np.log(bounds[0]), np.log(bounds[1])
    eig = np.exp(rng.uniform(lo, hi, size=n))
    v = haar_orthogonal(n, rng)
    m = (v * eig) @ v.T
    return 0.5 * (m + m.T)


def random_weights(rng: np.random.Generator, *, ranges: WeightRanges | None = None) -> Weights:
    """Draw random weights: Haar-random eigenvectors, log-uniform eigenvalues.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness (the only one; the draw is reproducible from its state).
    ranges : WeightRanges, optional
        Eigenvalue ranges; default ``WeightRanges()`` (P, Q in [0.1, 10], R in [0.01, 10]).

    Returns
    -------
    Weights
        With λ_min(R) ≥ ``ranges.r[0]`` ≥ 0.01.

    Examples
    --------
    >>> w = random_weights(np.random.default_rng(0))
    >>> bool(np.linalg.eigvalsh(w.R)[0] >= 0.01 * (1 - 1e-12))
    True
    """
    rg = ranges if ranges is not None else WeightRanges()
    return Weights(
        _random_spd(rng, N_STATES, rg.p),
        _random_spd(rng, N_STATES, rg.q),
        _random_spd(rng, N_INPUTS, rg.r),
    )
