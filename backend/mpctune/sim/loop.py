"""The compiled closed loop: region MPC fast path + AirPath4 ``step_kernel`` in one numba loop.

The loop runs sample by sample in numba and returns to Python only for a sample whose QP
the fast path cannot settle exactly (a state bound binds, or the box active set hit its
cap); Python solves that QP with the controller's OSQP workspace, and the loop resumes
with that input.  The result is the same trajectory as the sample-by-sample
:class:`~mpctune.mpc.RegionController` loop, at the speed of compiled code.
"""

from __future__ import annotations

from collections.abc import Sequence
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
def _moved(x_ref: FloatArray, u_ref: FloatArray, x_prev: FloatArray, u_prev: FloatArray) -> bool:
    """Whether the feedforward point differs from the previous sample's."""
    for j in range(x_ref.shape[0]):
        if x_ref[j] != x_prev[j]:
            return True
    for j in range(u_ref.shape[0]):  # noqa: SIM110 (explicit loop: numba, no generators)
        if u_ref[j] != u_prev[j]:
            return True
    return False


@numba.njit(cache=True)
def closed_loop_kernel(
    k_start: int,
    x_traj: FloatArray,
    u_traj: FloatArray,
    codes: NDArray[np.int8],
    iters: NDArray[np.int32],
    omega_ws: FloatArray,
    theta: FloatArray,
    region: NDArray[np.int64],
    x_ref: FloatArray,
    u_ref: FloatArray,
    dt: float,
    p: FloatArray,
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
) -> int:
    """Run samples ``k_start …`` of a (switched) closed loop until done or a QP needs OSQP.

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
    theta : ndarray, shape (n + 1, 2)
        Operating point at each sample.
    region : ndarray of int, shape (n + 1,)
        Active controller (index into the stacked QP arrays) at each sample.
    x_ref, u_ref : ndarray, shapes (n + 1, 4), (n + 1, 3)
        Feedforward point (x_r*, u_r*) at each sample.
    dt, p, s_x, s_u :
        Sample time [s], packed plant parameters, state and input scales.
    gain, state_gain, H_inv, Phi_c, Gamma_c : ndarray
        The controllers' :class:`mpctune.mpc.CondensedQP` arrays stacked on axis 0.
    con_states, x_lo_abs, x_hi_abs : ndarray
        Constrained states and their absolute bounds.
    mode : int
        MODE_MPC, or MODE_FIXED_GAIN (unconstrained first-move gain, clipped: lower bound).

    Returns
    -------
    int
        ``n + 1`` when finished, else the sample index whose QP must be solved by OSQP.
    """
    n: int = u_traj.shape[0] - 1
    n_u, nc = gain.shape[1], Phi_c.shape[1]
    U = np.zeros(n_u)
    u_lo, u_hi = np.empty(n_u), np.empty(n_u)
    x_lo, x_hi = np.empty(nc), np.empty(nc)
    x0 = np.empty(4)
    u = np.empty(3)
    fresh = True  # bounds not yet computed in this call
    for k in range(k_start, n + 1):
        x = x_traj[k]
        if k == k_start and codes[k] == SAMPLE_OSQP:
            for j in range(3):
                u[j] = u_traj[k, j]
        else:
            r = region[k]
            xr, ur = x_ref[k], u_ref[k]
            for j in range(4):
                x0[j] = (x[j] - xr[j]) / s_x[j]
            if mode == MODE_FIXED_GAIN:
                for j in range(3):
                    s = 0.0
                    for c in range(4):
                        s += gain[r, j, c] * x0[c]
                    U[j] = s
                codes[k] = SAMPLE_FIXED_GAIN
            else:
                if fresh or _moved(xr, ur, x_ref[k - 1], u_ref[k - 1]):
                    _sample_bounds(
                        xr, ur, s_x, s_u, con_states, x_lo_abs, x_hi_abs, u_lo, u_hi, x_lo, x_hi
                    )
                    fresh = False
                status, it = fast_qp_solve(
                    x0, gain[r], state_gain[r], H_inv[r], Phi_c[r], Gamma_c[r],
                    u_lo, u_hi, x_lo, x_hi, U,
                )  # fmt: skip
                iters[k] = it
                if status != FAST_UNCONSTRAINED and status != FAST_BOX:
                    return k
                codes[k] = status
            for j in range(3):
                u[j] = min(max(ur[j] + s_u[j] * U[j], INPUT_LOWER[j]), INPUT_UPPER[j])
        for j in range(3):
            u_traj[k, j] = u[j]
        if k < n:
            x_traj[k + 1] = step_kernel(x, u, theta[k], dt, p, omega_ws)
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
class LoopSchedule:
    """Per-sample data of a compiled run (n + 1 samples, C-contiguous).

    Attributes
    ----------
    theta : ndarray, shape (n + 1, 2)
        Operating point (n_e [rpm], u_δ [mg/cycle]).
    region : ndarray of int, shape (n + 1,)
        Index of the active controller.
    x_ref, u_ref : ndarray, shapes (n + 1, 4), (n + 1, 3)
        Feedforward point (x_r*, u_r*).
    """

    theta: FloatArray
    region: NDArray[np.int64]
    x_ref: FloatArray
    u_ref: FloatArray

    @classmethod
    def constant(
        cls, theta: FloatArray, x_ref: FloatArray, u_ref: FloatArray, n: int
    ) -> LoopSchedule:
        """``n`` samples at one θ and feedforward point, controller 0."""
        return cls(
            theta=np.ascontiguousarray(np.tile(theta, (n, 1))),
            region=np.zeros(n, dtype=np.int64),
            x_ref=np.ascontiguousarray(np.tile(x_ref, (n, 1))),
            u_ref=np.ascontiguousarray(np.tile(u_ref, (n, 1))),
        )


@dataclass(frozen=True)
class LoopResult:
    """States (n+1, 4), inputs (n+1, 3) and per-sample codes (n+1,) of a compiled run."""

    x: FloatArray
    u: FloatArray
    codes: NDArray[np.int8]


def _stack(controllers: Sequence[RegionController], name: str) -> FloatArray:
    return np.ascontiguousarray(np.stack([getattr(c.qp, name) for c in controllers]))


def run_switched_loop(
    controllers: Sequence[RegionController],
    x_start: FloatArray,
    schedule: LoopSchedule,
    *,
    dt: float,
    params: FloatArray,
    fixed_gain: bool = False,
) -> LoopResult:
    """Compiled closed loop on AirPath4 of controllers switched by a precomputed schedule.

    Parameters
    ----------
    controllers : sequence of RegionController
        Set up, ``solver="auto"``, same horizon, scaling and state bounds; their ``stats``
        are updated.
    x_start : ndarray, shape (4,)
        Initial state (physical units).
    schedule : LoopSchedule
        Per sample θ, controller index and feedforward point; n + 1 samples.
    dt : float
        Sample time [s].
    params : ndarray
        Packed plant parameters (:func:`mpctune.plant.parameters.params_vector`).
    fixed_gain : bool
        Apply the clipped unconstrained first-move gain instead of the MPC (the speed
        lower bound of the benchmark).
    """
    first = controllers[0]
    n1 = schedule.theta.shape[0]
    x_traj = np.zeros((n1, 4))
    x_traj[0] = x_start
    u_traj = np.zeros((n1, 3))
    codes = np.full(n1, -1, dtype=np.int8)
    iters = np.zeros(n1, dtype=np.int32)
    omega_ws = np.zeros(1)
    s_x, s_u = first.scaling.state, first.scaling.input
    con = first.state_bounds.constrained
    lo_abs = np.ascontiguousarray(first.state_bounds.lower[con])
    hi_abs = np.ascontiguousarray(first.state_bounds.upper[con])
    gain, state_gain, H_inv, Phi_c, Gamma_c = (
        _stack(controllers, a) for a in ("gain", "state_gain", "H_inv", "Phi_c", "Gamma_c")
    )
    mode = MODE_FIXED_GAIN if fixed_gain else MODE_MPC
    k = 0
    while k < n1:
        k = int(closed_loop_kernel(
            k, x_traj, u_traj, codes, iters, omega_ws, schedule.theta, schedule.region,
            schedule.x_ref, schedule.u_ref, dt, params, s_x, s_u, gain, state_gain, H_inv,
            Phi_c, Gamma_c, con, lo_abs, hi_abs, mode,
        ))  # fmt: skip
        if k < n1:
            ctrl = controllers[int(schedule.region[k])]
            x_r, u_r = schedule.x_ref[k], schedule.u_ref[k]
            bounds = ctrl.bounds(x_r, u_r)
            U = ctrl.solve_scaled((x_traj[k] - x_r) / s_x, bounds)
            u_traj[k] = np.clip(u_r + s_u * U[:3], INPUT_LOWER, INPUT_UPPER)
            codes[k] = SAMPLE_OSQP
    if not fixed_gain:
        _count_fast_path(controllers, schedule.region, codes, iters)
    return LoopResult(x=x_traj, u=u_traj, codes=codes)


def _count_fast_path(
    controllers: Sequence[RegionController],
    region: NDArray[np.int64],
    codes: NDArray[np.int8],
    iters: NDArray[np.int32],
) -> None:
    for j, ctrl in enumerate(controllers):
        mine = (region == j) & (codes != SAMPLE_OSQP)
        ctrl.stats.add_fast_path(
            n_unconstrained=int(np.count_nonzero(mine & (codes == 0))),
            n_box=int(np.count_nonzero(mine & (codes == 1))),
            active_set_iterations=int(iters[mine].sum()),
        )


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
    """Closed loop of one region's ``controller`` on AirPath4 at constant θ, around the
    region's (x_ss, u_ss); see :func:`run_switched_loop` (n_steps + 1 samples)."""
    region = controller.region
    schedule = LoopSchedule.constant(
        np.asarray(theta, dtype=np.float64),
        np.asarray(region.x_ss, dtype=np.float64),
        np.asarray(region.u_ss, dtype=np.float64),
        n_steps + 1,
    )
    return run_switched_loop(
        [controller], x_start, schedule, dt=dt, params=params, fixed_gain=fixed_gain
    )
