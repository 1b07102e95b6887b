"""The compiled closed loop: region MPC fast path + AirPath4 ``step_kernel`` in one numba loop.

The loop runs sample by sample in numba and returns to Python only for a sample whose QP
the fast path cannot settle exactly (a state bound binds, or the box active set hit its
cap); Python solves that QP with the controller's OSQP workspace, and the loop resumes
with that input.  The result is the same trajectory as the sample-by-sample
:class:`~mpctune.mpc.RegionController` loop, at the speed of compiled code.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from mpctune.mpc import RegionController
from mpctune.mpc.fastpath import FAST_BOX, FAST_UNCONSTRAINED, fast_qp_solve
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER
from mpctune.plant.airpath4 import step_kernel

FloatArray = NDArray[np.float64]

#: Per-sample code of how the input was obtained (besides the fast-path statuses 0, 1).
SAMPLE_OSQP = 2
SAMPLE_FIXED_GAIN = 4

MODE_MPC = 0
MODE_FIXED_GAIN = 1


@numba.njit(cache=True)
def closed_loop_kernel(
    k_start: int,
    x_traj: FloatArray,
    u_traj: FloatArray,
    codes: NDArray[np.int8],
    iters: NDArray[np.int32],
    omega_ws: FloatArray,
    theta: FloatArray,
    dt: float,
    p: FloatArray,
    x_ref: FloatArray,
    u_ref: FloatArray,
    s_x: FloatArray,
    s_u: FloatArray,
    gain: FloatArray,
    state_gain: FloatArray,
    H_inv: FloatArray,
    Phi_c: FloatArray,
    Gamma_c: FloatArray,
    u_lo: FloatArray,
    u_hi: FloatArray,
    x_lo: FloatArray,
    x_hi: FloatArray,
    mode: int,
) -> int:
    """Run samples ``k_start …`` of the closed loop until done or a QP needs OSQP.

    Parameters
    ----------
    k_start : int
        First sample to compute.  If ``codes[k_start] == SAMPLE_OSQP`` its input
        ``u_traj[k_start]`` was supplied by the caller and is applied as is.
    x_traj : ndarray, shape (n + 1, 4)
        States; row 0 is the initial state, rows k + 1 are written.
    u_traj : ndarray, shape (n + 1, 3)
        Inputs [% open] applied over [k Ts, (k+1) Ts); row n is the command at the last state.
    codes : ndarray of int8, shape (n + 1,)
        Written: fast-path status (0 unconstrained, 1 box) or SAMPLE_FIXED_GAIN.
    iters : ndarray of int32, shape (n + 1,)
        Written: box active-set iterations.
    omega_ws : ndarray, shape (1,)
        Turbo-speed warm start of ``step_kernel``.
    theta, dt, p :
        Operating point (2,), sample time [s], packed plant parameters.
    x_ref, u_ref, s_x, s_u :
        Feedforward point and scales.
    gain … x_hi :
        The region's condensed QP and bounds (:class:`mpctune.mpc.CondensedQP`, QPBounds).
    mode : int
        MODE_MPC, or MODE_FIXED_GAIN (unconstrained first-move gain, clipped: lower bound).

    Returns
    -------
    int
        ``n + 1`` when finished, else the sample index whose QP must be solved by OSQP.
    """
    n: int = u_traj.shape[0] - 1
    U = np.zeros(gain.shape[0])
    x0 = np.empty(4)
    u = np.empty(3)
    for k in range(k_start, n + 1):
        x = x_traj[k]
        if k == k_start and codes[k] == SAMPLE_OSQP:
            for j in range(3):
                u[j] = u_traj[k, j]
        else:
            for j in range(4):
                x0[j] = (x[j] - x_ref[j]) / s_x[j]
            if mode == MODE_FIXED_GAIN:
                for j in range(3):
                    s = 0.0
                    for c in range(4):
                        s += gain[j, c] * x0[c]
                    U[j] = s
                codes[k] = SAMPLE_FIXED_GAIN
            else:
                status, it = fast_qp_solve(
                    x0, gain, state_gain, H_inv, Phi_c, Gamma_c, u_lo, u_hi, x_lo, x_hi, U
                )
                iters[k] = it
                if status != FAST_UNCONSTRAINED and status != FAST_BOX:
                    return k
                codes[k] = status
            for j in range(3):
                u[j] = min(max(u_ref[j] + s_u[j] * U[j], INPUT_LOWER[j]), INPUT_UPPER[j])
        for j in range(3):
            u_traj[k, j] = u[j]
        if k < n:
            x_traj[k + 1] = step_kernel(x, u, theta, dt, p, omega_ws)
    return n + 1


def _flush_if_plant_changed() -> None:
    """Drop the on-disk cache of :func:`closed_loop_kernel` if its callees' code is newer.

    Numba compiles ``step_kernel`` and the QP fast path into this kernel but keys the cache
    only on this file, so a changed plant or fast path would otherwise run stale.  Uses
    numba's cache object (not public API); if its layout differs nothing is done.
    """
    import mpctune.plant as plant_pkg
    from mpctune.mpc import fastpath

    kernel: Any = closed_loop_kernel
    try:
        index = Path(kernel._cache._cache_file._index_path)
        sources = [*Path(plant_pkg.__file__).parent.glob("*.py"), Path(fastpath.__file__)]
        newest = max(f.stat().st_mtime for f in sources)
        if index.exists() and index.stat().st_mtime < newest:
            kernel._cache.flush()
    except (AttributeError, OSError, ValueError):
        return


_flush_if_plant_changed()


@dataclass(frozen=True)
class LoopResult:
    """States (n+1, 4), inputs (n+1, 3) and per-sample codes (n+1,) of a compiled run."""

    x: FloatArray
    u: FloatArray
    codes: NDArray[np.int8]


def run_compiled_loop(
    controller: RegionController,
    x_start: FloatArray,
    theta: FloatArray,
    *,
    n_steps: int,
    dt: float,
    params: FloatArray,
    fixed_gain: bool = False,
) -> LoopResult:
    """Closed loop of ``controller`` on AirPath4 from ``x_start`` at constant θ.

    Parameters
    ----------
    controller : RegionController
        Set up; its ``solver`` must be ``"auto"`` (the OSQP-only loop is the Python one).
        Its ``stats`` are updated.
    x_start : ndarray, shape (4,)
        Initial state (physical units).
    theta : ndarray, shape (2,)
    n_steps : int
        Number of plant intervals (the result has n_steps + 1 samples).
    dt : float
        Sample time [s].
    params : ndarray
        Packed plant parameters (:func:`mpctune.plant.parameters.params_vector`).
    fixed_gain : bool
        Apply the clipped unconstrained first-move gain instead of the MPC (the speed
        lower bound of the benchmark).
    """
    qp = controller.qp
    region = controller.region
    x_ref = np.ascontiguousarray(region.x_ss, dtype=np.float64)
    u_ref = np.ascontiguousarray(region.u_ss, dtype=np.float64)
    bounds = controller.bounds(x_ref, u_ref)
    x_traj = np.zeros((n_steps + 1, 4))
    x_traj[0] = x_start
    u_traj = np.zeros((n_steps + 1, 3))
    codes = np.full(n_steps + 1, -1, dtype=np.int8)
    iters = np.zeros(n_steps + 1, dtype=np.int32)
    omega_ws = np.zeros(1)
    s_x, s_u = controller.scaling.state, controller.scaling.input
    theta = np.ascontiguousarray(theta, dtype=np.float64)
    mode = MODE_FIXED_GAIN if fixed_gain else MODE_MPC
    k = 0
    while k <= n_steps:
        k = int(closed_loop_kernel(
            k, x_traj, u_traj, codes, iters, omega_ws, theta, dt, params,
            x_ref, u_ref, s_x, s_u, qp.gain, qp.state_gain, qp.H_inv, qp.Phi_c, qp.Gamma_c,
            bounds.u_lo, bounds.u_hi, bounds.x_lo, bounds.x_hi, mode,
        ))  # fmt: skip
        if k <= n_steps:
            x0 = (x_traj[k] - x_ref) / s_x
            U = controller.solve_scaled(x0, bounds)
            u_traj[k] = np.clip(u_ref + s_u * U[:3], INPUT_LOWER, INPUT_UPPER)
            codes[k] = SAMPLE_OSQP
    if not fixed_gain:
        fast = codes[codes != SAMPLE_OSQP]
        controller.stats.add_fast_path(
            n_unconstrained=int(np.count_nonzero(fast == 0)),
            n_box=int(np.count_nonzero(fast == 1)),
            active_set_iterations=int(iters[codes != SAMPLE_OSQP].sum()),
        )
    return LoopResult(x=x_traj, u=u_traj, codes=codes)
