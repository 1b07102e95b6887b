"""The exact fast path of the condensed QP (numba).

1. The unconstrained optimum ``U* = gain @ x̃_0``.  If it satisfies the input box and the
   state bounds it *is* the optimum of the (soft-)constrained QP (slack 0, nothing active).
2. Otherwise, when only input bounds bind: a primal active-set method on the box
   ``u_lo ≤ U ≤ u_hi`` that works on ``H⁻¹`` (precomputed), so each iteration solves only
   an (active × active) system.  It terminates when the KKT conditions hold to ``TOL``;
   the result is then the exact optimum of the box QP, and of the full QP if the predicted
   constrained states also satisfy their bounds.
3. When state bounds bind (or the box active set hit its cap): a dual active-set method
   (Goldfarb & Idnani, Math. Programming 27, 1983) on the *hard* QP — input box and
   state-bound rows — from the unconstrained optimum.  Each iteration adds the most
   violated row, or drops a row whose multiplier would turn negative, and solves only the
   (active × active) system ``C_W H⁻¹ C_Wᵀ``.  The controller's QP has *soft* state
   bounds with the exact penalty ``ρ_l Σ s + ρ_q‖s‖²/2``; its optimum is the hard one
   whenever the hard QP is feasible with every state-row multiplier ≤ ρ_l (then s = 0
   satisfies the slacks' KKT conditions), which is checked.
4. Anything else (the hard QP is infeasible, needs multipliers above ρ_l, or a cap was
   hit) is reported to the caller, who solves the soft QP on OSQP.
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
#: State bounds bind; solved exactly by the dual active set (4 is the loop's fixed-gain code).
FAST_STATE_QP = 5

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
def _row_times(i: int, v: FloatArray, Gamma_c: FloatArray) -> float:
    """``C_i · v`` for row ``i`` of the hard QP's constraints ``C U ≤ d``.

    Rows: 0…n−1 the input upper bounds (``e_i``), n…2n−1 the lower ones (``−e_i``),
    2n…2n+nc−1 the state upper bounds (``Γ_c[r]``), then the state lower ones (``−Γ_c[r]``).
    """
    n = v.shape[0]
    nc = Gamma_c.shape[0]
    if i < n:
        return float(v[i])
    if i < 2 * n:
        return -float(v[i - n])
    r = i - 2 * n
    sign = 1.0
    if r >= nc:
        r -= nc
        sign = -1.0
    s = 0.0
    for j in range(n):
        s += Gamma_c[r, j] * v[j]
    return sign * s


@numba.njit(cache=True)
def _row_column(i: int, H_inv: FloatArray, GH: FloatArray, out: FloatArray) -> None:
    """``out = H⁻¹ C_iᵀ`` (row numbering of :func:`_row_times`; ``GH = Γ_c H⁻¹``)."""
    n = H_inv.shape[0]
    nc = GH.shape[0]
    if i < 2 * n:
        j = i if i < n else i - n
        sign = 1.0 if i < n else -1.0
        for a in range(n):
            out[a] = sign * H_inv[j, a]
        return
    r = i - 2 * n
    sign = 1.0
    if r >= nc:
        r -= nc
        sign = -1.0
    for a in range(n):
        out[a] = sign * GH[r, a]


@numba.njit(cache=True)
def _working_optimum(
    U_unc: FloatArray,
    Gamma_c: FloatArray,
    d: FloatArray,
    work: NDArray[np.int64],
    w: int,
    cols: FloatArray,
    M: FloatArray,
    lam: FloatArray,
    x: FloatArray,
) -> bool:
    """Minimiser with the ``w`` working rows as equalities: ``λ`` and ``x`` written."""
    n = U_unc.shape[0]
    rhs = np.empty(w)
    for a in range(w):
        rhs[a] = _row_times(work[a], U_unc, Gamma_c) - d[work[a]]
    if w > 0 and not _cholesky_solve(M, rhs, w, lam):
        return False
    for j in range(n):
        s = U_unc[j]
        for a in range(w):
            s -= lam[a] * cols[a, j]
        x[j] = s
    return True


@numba.njit(cache=True)
def _drop(
    drop: int,
    work: NDArray[np.int64],
    w: int,
    in_work: NDArray[np.bool_],
    lam: FloatArray,
    cols: FloatArray,
    M: FloatArray,
) -> int:
    """Remove working row ``drop`` (an index into ``work``); returns the new count."""
    in_work[work[drop]] = False
    for a in range(drop, w - 1):
        work[a] = work[a + 1]
        lam[a] = lam[a + 1]
        cols[a, :] = cols[a + 1, :]
    for a in range(drop, w - 1):
        M[a, :w] = M[a + 1, :w]
    for a in range(drop, w - 1):
        M[:w, a] = M[:w, a + 1]
    return w - 1


@numba.njit(cache=True)
def dual_qp_solve(
    U_unc: FloatArray,
    H_inv: FloatArray,
    Gamma_c: FloatArray,
    GH: FloatArray,
    d: FloatArray,
    n_box: int,
    multiplier_cap: float,
    U: FloatArray,
    max_iter: int,
    warm: NDArray[np.int64],
) -> int:
    """Exact minimiser of ``½UᵀHU + fᵀU`` s.t. ``C U ≤ d`` (rows of :func:`_row_times`).

    Parameters
    ----------
    U_unc : ndarray, shape (n,)
        Unconstrained optimum ``−H⁻¹f``.
    H_inv, Gamma_c, GH : ndarray
        ``H⁻¹`` (n, n), the constrained-state rows ``Γ_c`` (nc, n) and ``Γ_c H⁻¹``.
    d : ndarray, shape (2n + 2nc,)
        Right-hand sides; ``+inf`` marks a row that does not exist.
    n_box : int
        2n: rows below it are input bounds, whose multipliers are not capped.
    multiplier_cap : float
        ρ_l: a state-row multiplier above it means the soft QP's optimum differs.
    U : ndarray, shape (n,)
        Output: the optimum (written only on success).
    max_iter : int
        Cap on added plus dropped rows.
    warm : ndarray of int, shape (n + 1,)
        Warm start: ``warm[0]`` rows ``warm[1:1 + warm[0]]`` (the previous solve's final
        working set) start the working set, less those whose multiplier comes out
        negative; overwritten with this solve's final working set (count 0 on failure).

    Returns
    -------
    int
        Iterations (≥ 1), or −1 if the QP is infeasible, a multiplier exceeds the cap, a
        working-set system is singular or the cap was reached.
    """
    n = U_unc.shape[0]
    m = d.shape[0]
    x = U_unc.copy()
    work = np.empty(n, dtype=np.int64)  # working set (linearly independent rows)
    in_work = np.zeros(m, dtype=np.bool_)
    lam = np.zeros(n + 1)
    cols = np.empty((n + 1, n))  # H⁻¹ C_aᵀ of the working rows, in working-set order
    M = np.empty((n + 1, n + 1))  # C_a H⁻¹ C_bᵀ of the working rows
    hp = np.empty(n)
    mwp = np.empty(n + 1)
    r = np.empty(n + 1)
    q = np.empty(n)
    w = 0
    for a in range(min(warm[0], n)):
        i = warm[1 + a]
        if i < 0 or i >= m or in_work[i] or not np.isfinite(d[i]):
            continue
        _row_column(i, H_inv, GH, cols[w])
        for b in range(w):
            M[w, b] = _row_times(i, cols[b], Gamma_c)
            M[b, w] = M[w, b]
        M[w, w] = _row_times(i, cols[w], Gamma_c)
        work[w] = i
        in_work[i] = True
        w += 1
    warm[0] = 0
    while w > 0:  # the warm set's own optimum, with non-negative multipliers only
        if not _working_optimum(U_unc, Gamma_c, d, work, w, cols, M, lam, x):
            for a in range(w):
                in_work[work[a]] = False
            w = 0
            for j in range(n):
                x[j] = U_unc[j]
            break
        most = -1
        for a in range(w):
            if lam[a] < 0.0 and (most < 0 or lam[a] < lam[most]):
                most = a
        if most < 0:
            break
        w = _drop(most, work, w, in_work, lam, cols, M)
    if w == 0:
        for j in range(n):
            x[j] = U_unc[j]
    it = 0
    while it < max_iter:
        p = -1
        worst = TOL
        for i in range(m):
            if in_work[i] or not np.isfinite(d[i]):
                continue
            v = _row_times(i, x, Gamma_c) - d[i]
            if v > worst:
                worst, p = v, i
        if p < 0:
            for a in range(w):
                if work[a] >= n_box and lam[a] > multiplier_cap:
                    return -1
            for j in range(n):
                U[j] = x[j]
            warm[0] = w
            warm[1 : 1 + w] = work[:w]
            return max(it, 1)
        _row_column(p, H_inv, GH, hp)
        mpp = _row_times(p, hp, Gamma_c)
        lam_p = 0.0
        while True:  # add p, dropping rows whose multipliers reach zero on the way
            it += 1
            if it > max_iter:
                return -1
            for a in range(w):
                mwp[a] = _row_times(work[a], hp, Gamma_c)
            if w > 0 and not _cholesky_solve(M, mwp, w, r):
                return -1
            for j in range(n):
                s = hp[j]
                for a in range(w):
                    s -= r[a] * cols[a, j]
                q[j] = s
            curvature = mpp
            for a in range(w):
                curvature -= mwp[a] * r[a]
            violation = _row_times(p, x, Gamma_c) - d[p]
            t_full = violation / curvature if curvature > 1e-12 * max(mpp, 1e-300) else np.inf
            if w == n:  # n independent rows span every direction: p depends on them, and
                t_full = np.inf  # its curvature left is rounding; only a drop makes room
            t_drop = np.inf
            drop = -1
            for a in range(w):
                if r[a] > 1e-12 and lam[a] / r[a] < t_drop:
                    t_drop, drop = lam[a] / r[a], a
            t = min(t_full, t_drop)
            if not np.isfinite(t):
                return -1  # p cannot be met with the working rows kept: infeasible
            t = max(t, 0.0)
            for j in range(n):
                x[j] -= t * q[j]
            for a in range(w):
                lam[a] -= t * r[a]
            lam_p += t
            if t_full <= t_drop:
                for a in range(w):
                    M[a, w] = mwp[a]
                    M[w, a] = mwp[a]
                M[w, w] = mpp
                cols[w, :] = hp
                lam[w] = lam_p
                work[w] = p
                in_work[p] = True
                w += 1
                break
            w = _drop(drop, work, w, in_work, lam, cols, M)
    return -1


@numba.njit(cache=True)
def hard_rows(
    x0: FloatArray,
    Phi_c: FloatArray,
    u_lo: FloatArray,
    u_hi: FloatArray,
    x_lo: FloatArray,
    x_hi: FloatArray,
) -> FloatArray:
    """The right-hand sides ``d`` of :func:`dual_qp_solve` for state ``x̃_0``."""
    n = u_lo.shape[0]
    nc, nx = Phi_c.shape
    d = np.empty(2 * n + 2 * nc)
    for i in range(n):
        d[i] = u_hi[i]
        d[n + i] = -u_lo[i]
    for r in range(nc):
        free = 0.0
        for j in range(nx):
            free += Phi_c[r, j] * x0[j]
        d[2 * n + r] = x_hi[r] - free if np.isfinite(x_hi[r]) else np.inf
        d[2 * n + nc + r] = free - x_lo[r] if np.isfinite(x_lo[r]) else np.inf
    return d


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
    multiplier_cap: float,
    GH: FloatArray,
    warm: NDArray[np.int64],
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
        Output: the optimal input sequence when the status is 0, 1 or FAST_STATE_QP, else
        an input-feasible fallback: the box optimum (status 2) or the clipped
        unconstrained optimum (status 3).
    multiplier_cap : float
        ρ_l of the soft QP's slack penalty (:class:`mpctune.mpc.OsqpSettings`); 0 turns
        step 3 off.
    GH : ndarray, shape (nc, N·nu)
        ``Γ_c H⁻¹`` (:attr:`mpctune.mpc.condensed.CondensedQP.Gamma_c_H_inv`).
    warm : ndarray of int, shape (N·nu + 1,)
        The dual active set's warm start (:func:`dual_qp_solve`), kept by the caller across
        samples; cleared when a sample is settled without it.

    Returns
    -------
    (status, iterations)
        status is one of FAST_UNCONSTRAINED, FAST_BOX, FAST_STATE_QP, FAST_STATE_BOUND,
        FAST_CYCLED; iterations counts box and dual active-set iterations.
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
    U_unc = U.copy()
    if inside:
        nc = state_gain.shape[0]
        for r in range(nc):
            s = 0.0
            for j in range(nx):
                s += state_gain[r, j] * x0[j]
            if s > x_hi[r] + TOL or s < x_lo[r] - TOL:
                for i in range(n):  # input-feasible fallback for the caller
                    U[i] = min(max(U_unc[i], u_lo[i]), u_hi[i])
                return _after_state_bound(
                    FAST_STATE_BOUND, 0, x0, U_unc, H_inv, Phi_c, Gamma_c,
                    u_lo, u_hi, x_lo, x_hi, multiplier_cap, U, GH, warm,
                )  # fmt: skip
        warm[0] = 0
        return FAST_UNCONSTRAINED, 0
    iters = box_qp_solve(U_unc, H_inv, u_lo, u_hi, U, 4 * n + 10)
    if iters < 0:
        for i in range(n):
            U[i] = min(max(U_unc[i], u_lo[i]), u_hi[i])
        return _after_state_bound(
            FAST_CYCLED, 4 * n + 10, x0, U_unc, H_inv, Phi_c, Gamma_c,
            u_lo, u_hi, x_lo, x_hi, multiplier_cap, U, GH, warm,
        )  # fmt: skip
    if not state_bounds_hold(Phi_c, Gamma_c, x0, U, x_lo, x_hi):
        return _after_state_bound(
            FAST_STATE_BOUND, iters, x0, U_unc, H_inv, Phi_c, Gamma_c,
            u_lo, u_hi, x_lo, x_hi, multiplier_cap, U, GH, warm,
        )  # fmt: skip
    warm[0] = 0
    return FAST_BOX, iters


@numba.njit(cache=True)
def _after_state_bound(
    status: int,
    iters: int,
    x0: FloatArray,
    U_unc: FloatArray,
    H_inv: FloatArray,
    Phi_c: FloatArray,
    Gamma_c: FloatArray,
    u_lo: FloatArray,
    u_hi: FloatArray,
    x_lo: FloatArray,
    x_hi: FloatArray,
    multiplier_cap: float,
    U: FloatArray,
    GH: FloatArray,
    warm: NDArray[np.int64],
) -> tuple[int, int]:
    """Step 3 of the module docstring: the dual active set on the hard QP; on failure keep
    ``status`` and the fallback in ``U`` (overwritten only on success)."""
    if multiplier_cap <= 0.0:
        warm[0] = 0
        return status, iters
    d = hard_rows(x0, Phi_c, u_lo, u_hi, x_lo, x_hi)
    n = U_unc.shape[0]
    dual = dual_qp_solve(
        U_unc, H_inv, Gamma_c, GH, d, 2 * n, multiplier_cap, U, 4 * d.shape[0], warm
    )
    if dual < 0:
        return status, iters
    return FAST_STATE_QP, iters + dual
