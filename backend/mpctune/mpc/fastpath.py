"""The exact fast path of the condensed QP (numba).

1. The unconstrained optimum ``U* = gain @ x̃_0``.  If it satisfies the input box and the
   state bounds it *is* the optimum of the (soft-)constrained QP (slack 0, nothing active).
2. Otherwise, when only input bounds bind: a primal active-set method on the box
   ``u_lo ≤ U ≤ u_hi`` that works on ``H⁻¹`` (precomputed), so each iteration solves only
   an (active × active) system.  It terminates when the KKT conditions hold to ``TOL``;
   the result is then the exact optimum of the box QP, and of the full QP if the predicted
   constrained states also satisfy their bounds.
3. Anything else (state bounds bind, or the active set exceeded its iteration cap) is
   reported to the caller, who falls back to OSQP.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Status codes of :func:`fast_qp_solve`.
FAST_UNCONSTRAINED = 0
FAST_BOX = 1
FAST_STATE_BOUND = 2
FAST_CYCLED = 3

#: Feasibility / optimality tolerance in scaled units (inputs /10 %: 1e-9 ≙ 1e-8 %).
TOL = 1e-9


@numba.njit(cache=True)
def _cholesky_solve(M: FloatArray, rhs: FloatArray, m: int, out: FloatArray) -> bool:
    """Solve ``M[:m,:m] out[:m] = rhs[:m]`` for SPD M in place of a scratch factor."""
    L = np.zeros((m, m))
    for j in range(m):
        s = M[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if s <= 0.0:
            return False
        d = np.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, m):
            t = M[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
    for i in range(m):
        t = rhs[i]
        for k in range(i):
            t -= L[i, k] * out[k]
        out[i] = t / L[i, i]
    for i in range(m - 1, -1, -1):
        t = out[i]
        for k in range(i + 1, m):
            t -= L[k, i] * out[k]
        out[i] = t / L[i, i]
    return True


@numba.njit(cache=True)
def _equality_optimum(
    U_unc: FloatArray,
    H_inv: FloatArray,
    side: NDArray[np.int8],
    u_lo: FloatArray,
    u_hi: FloatArray,
    U_out: FloatArray,
    lam_full: FloatArray,
) -> bool:
    """Minimiser with the variables in the working set fixed at their bounds.

    ``U = U_unc − H⁻¹[:, W] λ`` with ``H⁻¹[W, W] λ = U_unc[W] − b_W``; ``lam_full[i]`` gets
    the multiplier of variable ``i`` (0 if free).  Returns False on a singular system.
    """
    n = U_unc.shape[0]
    idx = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        lam_full[i] = 0.0
        if side[i] != 0:
            idx[m] = i
            m += 1
    for i in range(n):
        U_out[i] = U_unc[i]
    if m == 0:
        return True
    M = np.empty((m, m))
    rhs = np.empty(m)
    lam = np.empty(m)
    for a in range(m):
        ia = idx[a]
        b = u_hi[ia] if side[ia] > 0 else u_lo[ia]
        rhs[a] = U_unc[ia] - b
        for c in range(m):
            M[a, c] = H_inv[ia, idx[c]]
    if not _cholesky_solve(M, rhs, m, lam):
        return False
    for i in range(n):
        s = 0.0
        for a in range(m):
            s += H_inv[i, idx[a]] * lam[a]
        U_out[i] -= s
    for a in range(m):
        ia = idx[a]
        U_out[ia] = u_hi[ia] if side[ia] > 0 else u_lo[ia]
        lam_full[ia] = lam[a]
    return True


@numba.njit(cache=True)
def box_qp_solve(
    U_unc: FloatArray,
    H_inv: FloatArray,
    u_lo: FloatArray,
    u_hi: FloatArray,
    U: FloatArray,
    max_iter: int,
) -> int:
    """Exact minimiser of ``½UᵀHU + fᵀU`` on the box, given ``U_unc = −H⁻¹f``.

    Primal active set started at the clipped unconstrained optimum.  Writes the optimum
    into ``U`` and returns the number of iterations, or −1 if ``max_iter`` was reached or
    a working-set system was singular (the caller then falls back to another solver).
    """
    n = U_unc.shape[0]
    side = np.zeros(n, dtype=np.int8)
    for i in range(n):
        if U_unc[i] > u_hi[i]:
            side[i] = 1
            U[i] = u_hi[i]
        elif U_unc[i] < u_lo[i]:
            side[i] = -1
            U[i] = u_lo[i]
        else:
            U[i] = U_unc[i]
    target = np.empty(n)
    lam = np.empty(n)
    for it in range(max_iter):
        if not _equality_optimum(U_unc, H_inv, side, u_lo, u_hi, target, lam):
            return -1
        alpha = 1.0
        block = -1
        for i in range(n):
            if side[i] != 0:
                continue
            d = target[i] - U[i]
            if target[i] > u_hi[i] + TOL and d > 0.0:
                a = (u_hi[i] - U[i]) / d
                if a < alpha:
                    alpha, block = a, i
            elif target[i] < u_lo[i] - TOL and d < 0.0:
                a = (u_lo[i] - U[i]) / d
                if a < alpha:
                    alpha, block = a, i
        if block >= 0:
            alpha = max(alpha, 0.0)
            for i in range(n):
                U[i] += alpha * (target[i] - U[i])
            if target[block] > u_hi[block]:
                side[block] = 1
                U[block] = u_hi[block]
            else:
                side[block] = -1
                U[block] = u_lo[block]
            continue
        for i in range(n):
            U[i] = min(max(target[i], u_lo[i]), u_hi[i]) if side[i] == 0 else target[i]
        worst = -TOL
        release = -1
        for i in range(n):
            # Upper-bound multipliers must be ≥ 0, lower-bound ones ≤ 0.
            signed = side[i] * lam[i]
            if side[i] != 0 and signed < worst:
                worst, release = signed, i
        if release < 0:
            return it + 1
        side[release] = 0
    return -1


@numba.njit(cache=True)
def state_bounds_hold(
    Phi_c: FloatArray,
    Gamma_c: FloatArray,
    x0: FloatArray,
    U: FloatArray,
    x_lo: FloatArray,
    x_hi: FloatArray,
) -> bool:
    """Whether the predicted constrained states ``Φ_c x̃_0 + Γ_c U`` lie within bounds."""
    nc, nx = Phi_c.shape
    n = U.shape[0]
    for r in range(nc):
        s = 0.0
        for j in range(nx):
            s += Phi_c[r, j] * x0[j]
        for j in range(n):
            s += Gamma_c[r, j] * U[j]
        if s > x_hi[r] + TOL or s < x_lo[r] - TOL:
            return False
    return True


@numba.njit(cache=True)
def fast_qp_solve(
    x0: FloatArray,
    gain: FloatArray,
    state_gain: FloatArray,
    H_inv: FloatArray,
    Phi_c: FloatArray,
    Gamma_c: FloatArray,
    u_lo: FloatArray,
    u_hi: FloatArray,
    x_lo: FloatArray,
    x_hi: FloatArray,
    U: FloatArray,
) -> tuple[int, int]:
    """Exact QP solve where possible; see the module docstring.

    Parameters
    ----------
    x0 : ndarray, shape (nx,)
        Scaled deviation state x̃_0.
    gain, state_gain, H_inv, Phi_c, Gamma_c : ndarray
        From :class:`mpctune.mpc.condensed.CondensedQP`.
    u_lo, u_hi : ndarray, shape (N·nu,)
    x_lo, x_hi : ndarray, shape (nc,)
    U : ndarray, shape (N·nu,)
        Output: the optimal input sequence when the status is 0 or 1, else the box
        optimum (status 2) or the clipped unconstrained optimum (status 3).

    Returns
    -------
    (status, active_set_iterations)
        status is one of FAST_UNCONSTRAINED, FAST_BOX, FAST_STATE_BOUND, FAST_CYCLED.
    """
    n, nx = gain.shape
    inside = True
    for i in range(n):
        s = 0.0
        for j in range(nx):
            s += gain[i, j] * x0[j]
        U[i] = s
        if s > u_hi[i] + TOL or s < u_lo[i] - TOL:
            inside = False
    if inside:
        nc = state_gain.shape[0]
        for r in range(nc):
            s = 0.0
            for j in range(nx):
                s += state_gain[r, j] * x0[j]
            if s > x_hi[r] + TOL or s < x_lo[r] - TOL:
                return FAST_STATE_BOUND, 0
        return FAST_UNCONSTRAINED, 0
    U_unc = U.copy()
    iters = box_qp_solve(U_unc, H_inv, u_lo, u_hi, U, 4 * n + 10)
    if iters < 0:
        for i in range(n):
            U[i] = min(max(U_unc[i], u_lo[i]), u_hi[i])
        return FAST_CYCLED, 4 * n + 10
    if not state_bounds_hold(Phi_c, Gamma_c, x0, U, x_lo, x_hi):
        return FAST_STATE_BOUND, iters
    return FAST_BOX, iters
