"""Linearisation of AirPath4 about an operating point and zero-order-hold discretisation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import linalg

from mpctune.errors import InvalidInputError
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.airpath4_kernels import rhs_kernel
from mpctune.plant.envelope import check_inputs, check_state, check_theta
from mpctune.plant.parameters import FloatArray

_X_STEP = np.array([10.0, 10.0, 1e-5, 1e-6])  # Pa, Pa, kg/s, - : central-difference steps
_U_STEP = 1e-4  # % open
_OUTPUT_MATRIX = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class LinearModel:
    """Linear model ẋ = A x + B u, y = C x + D u (``Ts`` None) or x⁺ = A x + B u (``Ts`` s).

    Variables are deviations from the linearisation point in physical units: states
    (Pa, Pa, kg/s, -), inputs [% open], outputs (Pa, -).

    Attributes
    ----------
    A : ndarray, shape (4, 4)
    B : ndarray, shape (4, 3)
    C : ndarray, shape (2, 4)
    D : ndarray, shape (2, 3)
    Ts : float or None
        Sample time [s]; None for a continuous-time model.
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    Ts: float | None = None

    def discretise(self, Ts: float) -> LinearModel:
        """Zero-order-hold discretisation at sample time ``Ts`` [s] (matrix exponential).

        Examples
        --------
        >>> m = LinearModel(-np.eye(4), np.ones((4, 3)), np.ones((2, 4)), np.zeros((2, 3)))
        >>> round(float(m.discretise(0.02).A[0, 0]), 6)
        0.980199
        """
        if self.Ts is not None:
            raise InvalidInputError("model is already discrete; discretise a continuous model")
        if not (np.isfinite(Ts) and Ts > 0):
            raise InvalidInputError(f"sample time Ts must be positive [s], got {Ts}")
        n, m = self.B.shape
        block = np.zeros((n + m, n + m))
        block[:n, :n] = self.A
        block[:n, n:] = self.B
        phi = linalg.expm(block * Ts)
        return LinearModel(phi[:n, :n], phi[:n, n:], self.C.copy(), self.D.copy(), float(Ts))

    @property
    def poles(self) -> npt.NDArray[np.complex128]:
        """Eigenvalues of A (continuous: 1/s; discrete: z-plane), shape (4,)."""
        return np.asarray(np.linalg.eigvals(self.A), dtype=np.complex128)


def linearise(plant: AirPath4 | None, x: object, u: object, theta: object) -> LinearModel:
    """Continuous-time Jacobians of AirPath4 at (x, u, θ) by central differences.

    Parameters
    ----------
    plant : AirPath4 or None
    x : array_like, shape (4,)
        Linearisation state (usually a steady state).
    u : array_like, shape (3,)
        Inputs [% open].
    theta : array_like, shape (2,)
        Operating point (n_e [rpm], u_δ [mg/cycle]).

    Returns
    -------
    LinearModel
        ``Ts`` None; C selects (p_im, F_egr), D = 0.
    """
    plant = AirPath4() if plant is None else plant
    xv, uv, tv = check_state(x), check_inputs(u), check_theta(theta)
    out = np.empty(4)
    omega0 = rhs_kernel(xv, uv, tv, plant.vector, 0.0, out)

    def rates(xx: FloatArray, uu: FloatArray) -> FloatArray:
        res = np.empty(4)
        rhs_kernel(xx, uu, tv, plant.vector, omega0, res)
        return res

    A = np.empty((4, 4))
    for j in range(4):
        dx = np.zeros(4)
        dx[j] = _X_STEP[j]
        A[:, j] = (rates(xv + dx, uv) - rates(xv - dx, uv)) / (2 * _X_STEP[j])
    B = np.empty((4, 3))
    for j in range(3):
        du = np.zeros(3)
        du[j] = _U_STEP
        B[:, j] = (rates(xv, uv + du) - rates(xv, uv - du)) / (2 * _U_STEP)
    return LinearModel(A, B, _OUTPUT_MATRIX.copy(), np.zeros((2, 3)))
