"""The search space of the tuner: tuples of symmetric matrices in spectral sets.

A *point* is a tuple of symmetric matrices, one per block — ``(P, Q, R)`` for the MPC with
sizes (4, 4, 3).  Each block carries the spectral set it must stay in (``P, Q ⪰ 0``,
``R ⪰ d·I``, optionally a ceiling).  The optimiser works in *coordinates* of that space:

- ``"matrix"``: the matrices themselves, projected by eigenvalue clipping (the paper);
- ``"log"``: the matrix logarithm ``X = log W`` (same eigenvectors, log eigenvalues), whose
  feasible set is again a spectral box, so the projected method is unchanged; a step there is
  a *relative* change of the weights, which suits weights that span decades.

Both keep every point the optimiser evaluates symmetric and inside its block's set.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.tuning.cones import project_spectrum, symmetrise

FloatArray = NDArray[np.float64]
Point = tuple[FloatArray, ...]
Coordinates = Literal["matrix", "log"]


@dataclass(frozen=True)
class Block:
    """One symmetric matrix variable and the spectral set ``[lower, upper]`` it lives in.

    Attributes
    ----------
    size : int
        Matrix dimension ``n``.
    lower : float
        Eigenvalue floor (0: PSD cone; ``d > 0``: PD cone).
    upper : float
        Eigenvalue ceiling (``inf`` for a cone).
    """

    size: int
    lower: float = 0.0
    upper: float = math.inf


@dataclass(frozen=True)
class MatrixSpace:
    """A product of spectral sets with a choice of optimisation coordinates.

    Attributes
    ----------
    blocks : tuple of Block
        The matrix variables.
    coordinates : {"matrix", "log"}
        See the module docstring.
    log_floor : float
        In log coordinates, the smallest eigenvalue reachable (for blocks whose floor is 0).
    """

    blocks: tuple[Block, ...]
    coordinates: Coordinates = "matrix"
    log_floor: float = 1e-6

    @property
    def sizes(self) -> tuple[int, ...]:
        """Block dimensions."""
        return tuple(b.size for b in self.blocks)

    @property
    def dimension(self) -> int:
        """Number of free parameters (upper-triangle entries of all blocks)."""
        return sum(n * (n + 1) // 2 for n in self.sizes)

    def _bounds(self, block: Block) -> tuple[float, float]:
        if self.coordinates == "matrix":
            return block.lower, block.upper
        lo = max(block.lower, self.log_floor)
        return math.log(lo), math.log(block.upper) if math.isfinite(block.upper) else math.inf

    def project(self, params: Point) -> Point:
        """Project coordinates onto the feasible set (eigenvalue clipping per block)."""
        self._check(params)
        return tuple(
            project_spectrum(X, *self._bounds(b)) for X, b in zip(params, self.blocks, strict=True)
        )

    def to_weights(self, params: Point) -> Point:
        """Map (projected) coordinates to matrices inside every block's spectral set."""
        params = self.project(params)
        if self.coordinates == "matrix":
            return params
        return tuple(
            project_spectrum(_spectral_map(X, np.exp), b.lower, b.upper)
            for X, b in zip(params, self.blocks, strict=True)
        )

    def to_params(self, point: Point) -> Point:
        """Map matrices to coordinates (eigenvalues below the log floor are raised to it)."""
        self._check(point)
        if self.coordinates == "matrix":
            return self.project(point)
        out = []
        for W, b in zip(point, self.blocks, strict=True):
            lo, hi = self._bounds(b)
            floor, ceil = math.exp(lo), math.exp(hi) if math.isfinite(hi) else math.inf
            out.append(_spectral_map(project_spectrum(W, floor, ceil), np.log))
        return self.project(tuple(out))

    def to_vector(self, params: Point) -> FloatArray:
        """Flatten coordinates isometrically (off-diagonals scaled by √2), shape (dimension,)."""
        self._check(params)
        parts = []
        for X, n in zip(params, self.sizes, strict=True):
            iu = np.triu_indices(n)
            scale = np.where(iu[0] == iu[1], 1.0, math.sqrt(2.0))
            parts.append(symmetrise(X)[iu] * scale)
        return np.concatenate(parts)

    def from_vector(self, v: FloatArray) -> Point:
        """Inverse of :meth:`to_vector` (no projection)."""
        v = np.asarray(v, dtype=np.float64)
        if v.shape != (self.dimension,):
            raise InvalidInputError(f"expected a vector of {self.dimension}, got {v.shape}")
        out, k = [], 0
        for n in self.sizes:
            iu = np.triu_indices(n)
            m = len(iu[0])
            scale = np.where(iu[0] == iu[1], 1.0, math.sqrt(2.0))
            X = np.zeros((n, n))
            X[iu] = v[k : k + m] / scale
            out.append(X + np.triu(X, 1).T)
            k += m
        return tuple(out)

    def _check(self, point: Sequence[FloatArray]) -> None:
        if len(point) != len(self.blocks):
            raise InvalidInputError(f"expected {len(self.blocks)} blocks, got {len(point)}")
        for X, n in zip(point, self.sizes, strict=True):
            if np.shape(X) != (n, n):
                raise InvalidInputError(f"expected a {n}×{n} block, got shape {np.shape(X)}")


def _spectral_map(X: FloatArray, fn: np.ufunc) -> FloatArray:
    lam, V = np.linalg.eigh(symmetrise(X))
    return symmetrise((V * fn(lam)[None, :]) @ V.T)
