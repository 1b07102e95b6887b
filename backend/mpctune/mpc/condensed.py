"""The condensed QP of one region, built once per (region, weights).

Decision variables are the N future scaled input deviations ``U = (ũ_0, …, ũ_{N−1})``.
With the predictions ``X = (x̃_1, …, x̃_N) = Φ x̃_0 + Γ U`` the cost
``‖x̃_N‖_P + Σ_{i<N} (‖x̃_i‖_Q + ‖ũ_i‖_R)`` equals, up to a constant in x̃_0,
``Uᵀ H U + 2 x̃_0ᵀ Fᵀ U`` with

    H = Γᵀ Q̄ Γ + R̄,   F = Γᵀ Q̄ Φ,   Q̄ = blkdiag(Q, …, Q, P),   R̄ = blkdiag(R, …, R).

The QP solved is ``min ½ Uᵀ H U + (F x̃_0)ᵀ U`` subject to the input box and the
(softened) state bounds on the constrained states at steps 1…N:
``x_lo ≤ Φ_c x̃_0 + Γ_c U ≤ x_hi``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError, WeightsError
from mpctune.mpc.qpbuild import (
    gain_kernel,
    hessian_kernel,
    prediction_kernel,
    row_product_kernel,
    spd_inverse_kernel,
)
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER, Scaling, StateBounds
from mpctune.mpc.weights import Weights

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class CondensedQP:
    """Matrices of the condensed QP (all C-contiguous float64, scaled coordinates).

    Attributes
    ----------
    A, B : ndarray, shapes (nx, nx), (nx, nu)
        Scaled discrete model.
    horizon : int
        N.
    H : ndarray, shape (N·nu, N·nu)
        Hessian (symmetric positive definite).
    F : ndarray, shape (N·nu, nx)
        Linear term ``f = F x̃_0``.
    H_inv : ndarray, shape (N·nu, N·nu)
    gain : ndarray, shape (N·nu, nx)
        Unconstrained optimum ``U* = gain @ x̃_0`` (``= −H⁻¹ F``).
    Phi_c : ndarray, shape (nc, nx)
        Constrained predicted states, free response, ``nc = N·len(con_states)``;
        row ``i·len(con_states) + j`` is state ``con_states[j]`` at step ``i + 1``.
    Gamma_c : ndarray, shape (nc, N·nu)
        Constrained predicted states, forced response.
    state_gain : ndarray, shape (nc, nx)
        ``Phi_c + Gamma_c @ gain``: constrained states under the unconstrained optimum.
    Gamma_c_H_inv : ndarray, shape (nc, N·nu)
        ``Gamma_c @ H_inv`` (its rows are ``H⁻¹ Γ_c[r]ᵀ``: the dual active set's columns).
    con_states : ndarray of int, shape (n_con,)
        Which states carry bounds.
    """

    A: FloatArray
    B: FloatArray
    horizon: int
    H: FloatArray
    F: FloatArray
    H_inv: FloatArray
    gain: FloatArray
    Phi_c: FloatArray
    Gamma_c: FloatArray
    state_gain: FloatArray
    con_states: NDArray[np.int64]
    Gamma_c_H_inv: FloatArray

    @property
    def n_u(self) -> int:
        """Number of decision variables N·nu."""
        return int(self.H.shape[0])

    @property
    def n_con(self) -> int:
        """Number of state-constraint rows nc."""
        return int(self.Phi_c.shape[0])


def prediction_matrices(
    A: FloatArray, B: FloatArray, horizon: int
) -> tuple[FloatArray, FloatArray]:
    """Stacked predictions ``X = Φ x_0 + Γ U`` for steps 1…N.

    Returns
    -------
    Phi : ndarray, shape (N·nx, nx)
    Gamma : ndarray, shape (N·nx, N·nu), block lower triangular, block (i, j) = A^(i−j) B.
    """
    A = np.ascontiguousarray(A, dtype=np.float64)
    B = np.ascontiguousarray(B, dtype=np.float64)
    Phi, Gamma = prediction_kernel(A, B, int(horizon))
    return Phi, Gamma


def build_condensed_qp(
    A: FloatArray,
    B: FloatArray,
    weights: Weights,
    *,
    horizon: int,
    con_states: NDArray[np.int64],
) -> CondensedQP:
    """Build the condensed QP for a scaled discrete model (numba kernels, no BLAS).

    Parameters
    ----------
    A, B : ndarray, shapes (4, 4), (4, 3)
        Scaled discrete model (see :meth:`Scaling.scale_model`).
    weights : Weights
    horizon : int
        Prediction horizon N ≥ 1.
    con_states : ndarray of int
        Indices of states with bounds (see :attr:`StateBounds.constrained`).

    Raises
    ------
    WeightsError
        If the Hessian is not numerically positive definite.
    """
    if horizon < 1:
        raise InvalidInputError(f"horizon must be >= 1, got {horizon}")
    A = np.ascontiguousarray(A, dtype=np.float64)
    B = np.ascontiguousarray(B, dtype=np.float64)
    if A.shape != (4, 4) or B.shape != (4, 3) or not np.all(np.isfinite(A)):
        raise InvalidInputError(f"model must be 4×4, 4×3 and finite, got {A.shape}, {B.shape}")
    if not np.all(np.isfinite(B)):
        raise InvalidInputError("model B has non-finite entries")
    nx = B.shape[0]
    Phi, Gamma = prediction_kernel(A, B, int(horizon))
    H, F = hessian_kernel(Phi, Gamma, weights.P, weights.Q, weights.R, int(horizon))
    H_inv, ok = spd_inverse_kernel(H)
    if not ok:
        raise WeightsError("QP Hessian is not positive definite for these weights")
    con = np.asarray(con_states, dtype=np.int64)
    rows = (np.arange(horizon)[:, None] * nx + con[None, :]).ravel()
    Phi_c = np.ascontiguousarray(Phi[rows])
    Gamma_c = np.ascontiguousarray(Gamma[rows])
    gain, state_gain = gain_kernel(H_inv, F, Phi_c, Gamma_c)
    return CondensedQP(
        A=A,
        B=B,
        horizon=horizon,
        H=H,
        F=F,
        H_inv=H_inv,
        gain=gain,
        Phi_c=Phi_c,
        Gamma_c=Gamma_c,
        state_gain=state_gain,
        con_states=con,
        Gamma_c_H_inv=row_product_kernel(Gamma_c, H_inv),
    )


@dataclass(frozen=True, eq=False)
class QPBounds:
    """Bound vectors of the QP for one reference point (scaled deviation coordinates).

    Attributes
    ----------
    u_lo, u_hi : ndarray, shape (N·nu,)
        Input box ``(u_bound − u_r*) / s_u`` repeated over the horizon.
    x_lo, x_hi : ndarray, shape (nc,)
        State bounds ``(x_bound − x_r*) / s_x`` of the constrained states, ±inf where free.
    """

    u_lo: FloatArray
    u_hi: FloatArray
    x_lo: FloatArray
    x_hi: FloatArray


def qp_bounds(
    x_ref: FloatArray,
    u_ref: FloatArray,
    *,
    horizon: int,
    scaling: Scaling,
    state_bounds: StateBounds,
) -> QPBounds:
    """Bounds of the QP around the feedforward point (x_r*, u_r*).

    Parameters
    ----------
    x_ref : ndarray, shape (4,)
        x_r* in physical units.
    u_ref : ndarray, shape (3,)
        u_r* [% open].
    """
    u_lo = (INPUT_LOWER - u_ref) / scaling.input
    u_hi = (INPUT_UPPER - u_ref) / scaling.input
    con = state_bounds.constrained
    x_lo = (state_bounds.lower[con] - x_ref[con]) / scaling.state[con]
    x_hi = (state_bounds.upper[con] - x_ref[con]) / scaling.state[con]
    return QPBounds(
        u_lo=np.ascontiguousarray(np.tile(u_lo, horizon)),
        u_hi=np.ascontiguousarray(np.tile(u_hi, horizon)),
        x_lo=np.ascontiguousarray(np.tile(x_lo, horizon)),
        x_hi=np.ascontiguousarray(np.tile(x_hi, horizon)),
    )
