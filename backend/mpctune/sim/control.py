"""The compiled per-sample controller step shared by every plant's closed loop.

:func:`controller_sample` is the region MPC's fast path (closed form / box active set) for
one sample, the arithmetic of :meth:`mpctune.mpc.RegionController.make_step` with
``solver="auto"``.  The closed-loop kernel (:mod:`mpctune.sim.loop`) calls it with the
sample's feedforward point (x_r*, u_r*); a controller that shifts that point per sample
(e.g. by a disturbance estimate of an offset-free MPC) passes the shifted point instead —
the QP bounds follow whatever point it is given.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

from mpctune.mpc.fastpath import FAST_BOX, FAST_STATE_QP, FAST_UNCONSTRAINED, fast_qp_solve
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER

FloatArray = NDArray[np.float64]

#: Per-sample code of how the input was obtained (besides the fast-path statuses 0, 1).
SAMPLE_OSQP = 2
SAMPLE_FIXED_GAIN = 4

MODE_MPC = 0
MODE_FIXED_GAIN = 1

#: Entries of the workspace tuple of :func:`controller_workspace`.
WS_U, WS_U_LO, WS_U_HI, WS_X_LO, WS_X_HI, WS_X0, WS_POINT = range(7)


@numba.njit(cache=True)
def _sample_bounds(
    x_ref: FloatArray,
    u_ref: FloatArray,
    s_x: FloatArray,
    s_u: FloatArray,
    con_states: NDArray[np.int64],
    x_lo_abs: FloatArray,
    x_hi_abs: FloatArray,
    u_lo: FloatArray,
    u_hi: FloatArray,
    x_lo: FloatArray,
    x_hi: FloatArray,
) -> None:
    """QP bounds around (x_r*, u_r*), the arithmetic of :func:`mpctune.mpc.qp_bounds`."""
    nu = u_ref.shape[0]
    nc = con_states.shape[0]
    for i in range(u_lo.shape[0] // nu):
        for j in range(nu):
            u_lo[i * nu + j] = (INPUT_LOWER[j] - u_ref[j]) / s_u[j]
            u_hi[i * nu + j] = (INPUT_UPPER[j] - u_ref[j]) / s_u[j]
    for i in range(x_lo.shape[0] // nc):
        for j in range(nc):
            c = con_states[j]
            x_lo[i * nc + j] = (x_lo_abs[j] - x_ref[c]) / s_x[c]
            x_hi[i * nc + j] = (x_hi_abs[j] - x_ref[c]) / s_x[c]


@numba.njit(cache=True)
def _moved(x_ref: FloatArray, u_ref: FloatArray, point: FloatArray) -> bool:
    """Whether (x_ref, u_ref) differs from ``point`` (x then u; NaN: never computed)."""
    nx = x_ref.shape[0]
    for j in range(nx):
        if x_ref[j] != point[j]:
            return True
    for j in range(u_ref.shape[0]):  # noqa: SIM110 (explicit loop: numba, no generators)
        if u_ref[j] != point[nx + j]:
            return True
    return False


@numba.njit(cache=True)
def controller_workspace(
    n_u: int, n_con: int, nx: int, nu: int
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Scratch of :func:`controller_sample`: U, u_lo, u_hi (n_u,), x_lo, x_hi (n_con,),
    x0 (nx,) and the point (nx + nu,) the bounds were computed for (NaN: none yet)."""
    point = np.full(nx + nu, np.nan)
    return (
        np.zeros(n_u), np.empty(n_u), np.empty(n_u), np.empty(n_con), np.empty(n_con),
        np.empty(nx), point,
    )  # fmt: skip


@numba.njit(cache=True)
def controller_sample(
    x: FloatArray,
    x_ref: FloatArray,
    u_ref: FloatArray,
    r: int,
    s_x: FloatArray,
    s_u: FloatArray,
    gain: FloatArray,
    state_gain: FloatArray,
    H_inv: FloatArray,
    Phi_c: FloatArray,
    Gamma_c: FloatArray,
    con_states: NDArray[np.int64],
    x_lo_abs: FloatArray,
    x_hi_abs: FloatArray,
    mode: int,
    ws: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray],
    u: FloatArray,
    multiplier_cap: float,
    GH: FloatArray,
    warm: NDArray[np.int64],
) -> tuple[int, int]:
    """One sample of controller ``r``: the command for the measured state ``x``.

    Parameters
    ----------
    x : ndarray, shape (nx,)
        The MPC's state (physical units).
    x_ref, u_ref : ndarray, shapes (nx,), (nu,)
        Feedforward point (x_r*, u_r*) the controller regulates to.
    r : int
        Controller index into the stacked QP arrays.
    s_x, s_u, gain, state_gain, H_inv, Phi_c, Gamma_c, con_states, x_lo_abs, x_hi_abs, mode :
        As :func:`mpctune.sim.loop.closed_loop_kernel`.
    ws : tuple of ndarray
        :func:`controller_workspace`, kept across the samples of one run (the QP bounds
        are recomputed only when the point moves).
    u : ndarray, shape (nu,)
        Receives the command [% open], clipped to the actuator bounds.
    multiplier_cap : float
        The soft QP's ρ_l (:func:`mpctune.mpc.fastpath.fast_qp_solve`).
    GH, warm : ndarray
        Stacked ``Γ_c H⁻¹`` of the controllers and their dual warm starts (n_ctrl, N·nu + 1),
        as :func:`mpctune.mpc.fastpath.fast_qp_solve` (row ``r`` used).

    Returns
    -------
    status : int
        FAST_UNCONSTRAINED, FAST_BOX, FAST_STATE_QP or SAMPLE_FIXED_GAIN (``u`` written); any other
        value means the QP needs OSQP (``u`` not written).
    iterations : int
        Box and dual active-set iterations.
    """
    U, u_lo, u_hi, x_lo, x_hi, x0, point = ws
    nx, nu = x_ref.shape[0], u_ref.shape[0]
    for j in range(nx):
        x0[j] = (x[j] - x_ref[j]) / s_x[j]
    iterations = 0
    if mode == MODE_FIXED_GAIN:
        for j in range(nu):
            s = 0.0
            for c in range(nx):
                s += gain[r, j, c] * x0[c]
            U[j] = s
        status = SAMPLE_FIXED_GAIN
    else:
        if _moved(x_ref, u_ref, point):
            _sample_bounds(
                x_ref, u_ref, s_x, s_u, con_states, x_lo_abs, x_hi_abs, u_lo, u_hi, x_lo, x_hi
            )
            point[:nx] = x_ref
            point[nx:] = u_ref
        status, iterations = fast_qp_solve(
            x0, gain[r], state_gain[r], H_inv[r], Phi_c[r], Gamma_c[r],
            u_lo, u_hi, x_lo, x_hi, U, multiplier_cap, GH[r], warm[r],
        )  # fmt: skip
        if status != FAST_UNCONSTRAINED and status != FAST_BOX and status != FAST_STATE_QP:
            return status, iterations
    for j in range(nu):
        u[j] = min(max(u_ref[j] + s_u[j] * U[j], INPUT_LOWER[j]), INPUT_UPPER[j])
    return status, iterations
