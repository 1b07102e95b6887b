"""Numba kernels that build the condensed QP without BLAS.

Every tuning candidate needs its own QP, so the build is on the tuner's hot path.  Plain
compiled loops that exploit the block-triangular structure of Γ are as fast as
single-threaded BLAS at these sizes (N·nu = 60), never oversubscribe a shared machine with
BLAS threads, and give bit-identical results whatever the thread settings.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@numba.njit(cache=True)
def prediction_kernel(A: FloatArray, B: FloatArray, horizon: int) -> tuple[FloatArray, FloatArray]:
    """``Φ`` (N·nx, nx) with blocks A^i, i = 1…N, and block lower triangular ``Γ``
    (N·nx, N·nu) with block (i, j) = A^(i−j) B (steps 1…N)."""
    nx, nu = B.shape
    Phi = np.zeros((horizon * nx, nx))
    Gamma = np.zeros((horizon * nx, horizon * nu))
    power = np.eye(nx)
    impulse = B.copy()  # A^i B
    nxt = np.empty((nx, nx))
    nimp = np.empty((nx, nu))
    for i in range(horizon):
        for r in range(nx):
            for c in range(nx):
                s = 0.0
                for k in range(nx):
                    s += A[r, k] * power[k, c]
                nxt[r, c] = s
        power[:, :] = nxt
        Phi[i * nx : (i + 1) * nx, :] = power
        for j in range(horizon - i):  # block (i + j, j) = A^i B
            Gamma[(i + j) * nx : (i + j + 1) * nx, j * nu : (j + 1) * nu] = impulse
        for r in range(nx):
            for c in range(nu):
                s = 0.0
                for k in range(nx):
                    s += A[r, k] * impulse[k, c]
                nimp[r, c] = s
        impulse[:, :] = nimp
    return Phi, Gamma


@numba.njit(cache=True)
def hessian_kernel(
    Phi: FloatArray,
    Gamma: FloatArray,
    P: FloatArray,
    Q: FloatArray,
    R: FloatArray,
    horizon: int,
) -> tuple[FloatArray, FloatArray]:
    """``H = Γᵀ Q̄ Γ + R̄`` (exactly symmetric) and ``F = Γᵀ Q̄ Φ``, Q̄ = blkdiag(Q…Q, P)."""
    nx = Phi.shape[1]
    n = Gamma.shape[1]
    nu = n // horizon
    H = np.zeros((n, n))
    F = np.zeros((n, nx))
    WG = np.empty((nx, n))
    WP = np.empty((nx, nx))
    for i in range(horizon):
        W = P if i == horizon - 1 else Q
        m = (i + 1) * nu  # Γ's row block i is zero beyond column m
        r0 = i * nx
        for a in range(nx):
            for c in range(m):
                s = 0.0
                for k in range(nx):
                    s += W[a, k] * Gamma[r0 + k, c]
                WG[a, c] = s
            for c in range(nx):
                s = 0.0
                for k in range(nx):
                    s += W[a, k] * Phi[r0 + k, c]
                WP[a, c] = s
        for b in range(m):
            for c in range(b, m):
                s = 0.0
                for k in range(nx):
                    s += Gamma[r0 + k, b] * WG[k, c]
                H[b, c] += s
            for c in range(nx):
                s = 0.0
                for k in range(nx):
                    s += Gamma[r0 + k, b] * WP[k, c]
                F[b, c] += s
    for i in range(horizon):
        for a in range(nu):
            for c in range(a, nu):
                H[i * nu + a, i * nu + c] += R[a, c]
    for b in range(n):
        for c in range(b):
            H[b, c] = H[c, b]
    return H, F


@numba.njit(cache=True)
def spd_inverse_kernel(H: FloatArray) -> tuple[FloatArray, bool]:
    """Inverse of symmetric ``H`` through its Cholesky factor; ``ok`` False if not PD."""
    n = H.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        s = H[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return np.zeros((n, n)), False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = H[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    Li = np.zeros((n, n))  # L⁻¹, lower triangular
    for c in range(n):
        Li[c, c] = 1.0 / L[c, c]
        for r in range(c + 1, n):
            t = 0.0
            for k in range(c, r):
                t -= L[r, k] * Li[k, c]
            Li[r, c] = t / L[r, r]
    inv = np.empty((n, n))  # H⁻¹ = L⁻ᵀ L⁻¹
    for a in range(n):
        for b in range(a, n):
            s = 0.0
            for k in range(b, n):
                s += Li[k, a] * Li[k, b]
            inv[a, b] = s
            inv[b, a] = s
    return inv, True


@numba.njit(cache=True)
def row_product_kernel(G: FloatArray, S: FloatArray) -> FloatArray:
    """``G S`` for symmetric ``S`` (rows of G times S; here ``Γ_c H⁻¹``)."""
    nr, n = G.shape
    out = np.empty((nr, n))
    for r in range(nr):
        for a in range(n):
            s = 0.0
            for k in range(n):
                s += G[r, k] * S[k, a]
            out[r, a] = s
    return out


@numba.njit(cache=True)
def gain_kernel(
    H_inv: FloatArray, F: FloatArray, Phi_c: FloatArray, Gamma_c: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``gain = −H⁻¹ F`` and ``state_gain = Φ_c + Γ_c gain``."""
    n, nx = F.shape
    gain = np.empty((n, nx))
    for a in range(n):
        for c in range(nx):
            s = 0.0
            for k in range(n):
                s += H_inv[a, k] * F[k, c]
            gain[a, c] = -s
    nc = Phi_c.shape[0]
    state_gain = np.empty((nc, nx))
    for r in range(nc):
        for c in range(nx):
            s = Phi_c[r, c]
            for k in range(n):
                s += Gamma_c[r, k] * gain[k, c]
            state_gain[r, c] = s
    return gain, state_gain
