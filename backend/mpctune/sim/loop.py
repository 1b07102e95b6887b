"""The compiled closed loop: region MPC fast path + a plant kernel in one numba loop.

The loop runs sample by sample in numba and returns to Python only for a sample whose QP
the fast path cannot settle exactly (a state bound binds, or the box active set hit its
cap); Python solves that QP with the controller's OSQP workspace, and the loop resumes
with that input.  The result is the same trajectory as the sample-by-sample
:class:`~mpctune.mpc.RegionController` loop, at the speed of compiled code.

Every plant shares the controller step (:func:`mpctune.sim.control.controller_sample`);
the plant is AirPath4 (``step_kernel``), an AirPath4 variant with actuator delays and lags
(:func:`mpctune.plant.actuators.variant_advance`) or the higher-fidelity plant
(:func:`mpctune.plant.actuators.we_advance`), chosen by :class:`CompiledPlant`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc import RegionController
from mpctune.mpc.fastpath import FAST_BOX, FAST_STATE_QP, FAST_UNCONSTRAINED
from mpctune.mpc.offsetfree import estimate_step
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER
from mpctune.plant.actuators import variant_advance, we_advance, we_mpc_state
from mpctune.plant.airpath4 import step_kernel
from mpctune.sim.control import (
    MODE_FIXED_GAIN,
    MODE_MPC,
    SAMPLE_FIXED_GAIN,
    SAMPLE_OSQP,
    controller_sample,
    controller_workspace,
)
from mpctune.sim.plants import PLANT_AIRPATH4, PLANT_VARIANT, CompiledPlant

FloatArray = NDArray[np.float64]


@numba.njit(cache=True)
def _advance(
    kind: int,
    k: int,
    x_traj: FloatArray,
    z_traj: FloatArray,
    u_traj: FloatArray,
    u0: FloatArray,
    theta: FloatArray,
    dt: float,
    p: FloatArray,
    const: FloatArray,
    omega_ws: FloatArray,
) -> None:
    """Advance the plant over sample ``k``: write ``z_traj[k + 1]`` and ``x_traj[k + 1]``."""
    if kind == PLANT_AIRPATH4:
        x_traj[k + 1] = step_kernel(x_traj[k], u_traj[k], theta[k], dt, p, omega_ws)
    elif kind == PLANT_VARIANT:
        z_traj[k + 1] = variant_advance(z_traj[k], k, u_traj, u0, theta[k], dt, p, const, omega_ws)
        x_traj[k + 1] = z_traj[k + 1, :4]
    else:
        z_traj[k + 1] = we_advance(z_traj[k], k, u_traj, u0, theta[k], dt, p, const)
        we_mpc_state(z_traj[k + 1], u_traj[k, 0], theta[k], p, x_traj[k + 1])


@numba.njit(cache=True)
def closed_loop_kernel(
    k_start: int,
    x_traj: FloatArray,
    u_traj: FloatArray,
    codes: NDArray[np.int8],
    iters: NDArray[np.int32],
    theta: FloatArray,
    region: NDArray[np.int64],
    x_ref: FloatArray,
    u_ref: FloatArray,
    dt: float,
    kind: int,
    p: FloatArray,
    z_traj: FloatArray,
    u0: FloatArray,
    const: FloatArray,
    omega_ws: FloatArray,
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
    observer: OffsetFreeArrays,
    multiplier_cap: float,
    GH: FloatArray,
    warm: NDArray[np.int64],
) -> int:
    """Run samples ``k_start …`` of a (switched) closed loop until done or a QP needs OSQP.

    Parameters
    ----------
    k_start : int
        First sample to compute.  If ``codes[k_start] == SAMPLE_OSQP`` its input
        ``u_traj[k_start]`` was supplied by the caller and is applied as is.
    x_traj : ndarray, shape (n + 1, 4)
        The MPC's state; row 0 is the initial state, rows k + 1 are written.
    u_traj : ndarray, shape (n + 1, 3)
        Inputs [% open] applied over [k Ts, (k+1) Ts); row n is the command at the last state.
    codes : ndarray of int8, shape (n + 1,)
        Written: fast-path status (0 unconstrained, 1 box, 5 dual active set) or
        SAMPLE_FIXED_GAIN.
    iters : ndarray of int32, shape (n + 1,)
        Written: box active-set iterations.
    theta : ndarray, shape (n + 1, 2)
        Operating point at each sample.
    region : ndarray of int, shape (n + 1,)
        Active controller (index into the stacked QP arrays) at each sample.
    x_ref, u_ref : ndarray, shapes (n + 1, 4), (n + 1, 3)
        Feedforward point (x_r*, u_r*) at each sample.
    dt : float
        Sample time [s].
    kind : int
        PLANT_AIRPATH4, PLANT_VARIANT or PLANT_WAHLSTROM.
    p : ndarray
        Packed plant parameters.
    z_traj : ndarray, shape (n + 1, nz)
        The plant's own state (row 0 initial; AirPath4: ``x_traj`` itself).
    u0 : ndarray, shape (3,)
        Command held before sample 0 (the delay lines' past).
    const : ndarray
        Actuator constants (:func:`mpctune.plant.actuators.actuator_constants`).
    omega_ws : ndarray, shape (1,)
        Turbo-speed warm start of the AirPath4 kernels.
    s_x, s_u : ndarray
        State and input scales.
    gain, state_gain, H_inv, Phi_c, Gamma_c : ndarray
        The controllers' :class:`mpctune.mpc.CondensedQP` arrays stacked on axis 0.
    con_states, x_lo_abs, x_hi_abs : ndarray
        Constrained states and their absolute bounds.
    mode : int
        MODE_MPC, or MODE_FIXED_GAIN (unconstrained first-move gain, clipped: lower bound).
    observer : tuple
        Offset-free arrays (:func:`offset_free_arrays`): on/off flag, the controllers'
        :class:`~mpctune.mpc.offsetfree.OffsetFreeDesign` matrices stacked on axis 0, the
        running estimate (8,) and the per-sample point the controller used (written:
        estimate x̂ (n + 1, 4) and shifted x_r*, u_r*).  Off: the controller uses the
        measured state and the schedule's point, the paper's controller.
    multiplier_cap, GH, warm :
        The soft QP's ρ_l, the stacked ``Γ_c H⁻¹`` and the controllers' dual warm starts
        (kept across re-entries; :func:`mpctune.mpc.fastpath.fast_qp_solve`).

    Returns
    -------
    int
        ``n + 1`` when finished, else the sample index whose QP must be solved by OSQP.
    """
    n: int = u_traj.shape[0] - 1
    ws = controller_workspace(gain.shape[1], Phi_c.shape[1], 4, 3)
    u = np.empty(3)
    on, A, B, L, M_x, M_u, est, x_used, xr_used, ur_used = observer
    for k in range(k_start, n + 1):
        if k == k_start and codes[k] == SAMPLE_OSQP:
            u[:] = u_traj[k]
        else:
            r = region[k]
            if on:
                estimate_step(
                    x_traj[k], u_traj[max(k - 1, 0)], k > 0, x_ref[k], u_ref[k], s_x, s_u,
                    A[r], B[r], L[r], M_x[r], M_u[r], est, x_used[k], xr_used[k], ur_used[k],
                )  # fmt: skip
                xk, xrk, urk = x_used[k], xr_used[k], ur_used[k]
            else:
                xk, xrk, urk = x_traj[k], x_ref[k], u_ref[k]
            status, it = controller_sample(
                xk, xrk, urk, r, s_x, s_u, gain, state_gain,
                H_inv, Phi_c, Gamma_c, con_states, x_lo_abs, x_hi_abs, mode, ws, u, multiplier_cap,
                GH, warm,
            )  # fmt: skip
            iters[k] = it
            unsettled = status != FAST_UNCONSTRAINED and status != FAST_BOX
            if unsettled and status != FAST_STATE_QP and status != SAMPLE_FIXED_GAIN:
                return k
            codes[k] = status
        u_traj[k] = u
        if k < n:
            _advance(kind, k, x_traj, z_traj, u_traj, u0, theta, dt, p, const, omega_ws)
    return n + 1


OffsetFreeArrays = tuple[
    bool,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
    FloatArray,
]


def offset_free_arrays(controllers: Sequence[RegionController], n1: int) -> OffsetFreeArrays:
    """The kernel's offset-free argument for ``controllers`` over ``n1`` samples.

    On when the controllers have an observer (``offset_free`` given; all or none must);
    the estimate starts empty and carries over region switches.
    """
    observers = [c.observer for c in controllers]
    on = observers[0] is not None
    if any((o is not None) != on for o in observers):
        raise InvalidInputError("switched controllers must all be offset-free or none")
    nr = len(controllers)
    if on:
        designs = [o.design for o in observers if o is not None]
        A, B, L, M_x, M_u = (
            np.ascontiguousarray(np.stack([getattr(g, a) for g in designs]))
            for a in ("A", "B", "L", "M_x", "M_u")
        )
    else:
        A, B, L = np.zeros((nr, 4, 4)), np.zeros((nr, 4, 3)), np.zeros((nr, 8, 4))
        M_x, M_u = np.zeros((nr, 4, 4)), np.zeros((nr, 3, 4))
    used = (np.zeros((n1, 4)), np.zeros((n1, 4)), np.zeros((n1, 3)))
    return (on, A, B, L, M_x, M_u, np.zeros(8), *used)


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
    """A compiled run: the MPC's states x (n+1, 4), inputs u (n+1, 3), per-sample codes
    (n+1,) and the plant's own states z (n+1, nz)."""

    x: FloatArray
    u: FloatArray
    codes: NDArray[np.int8]
    z: FloatArray


def _stack(controllers: Sequence[RegionController], name: str) -> FloatArray:
    return np.ascontiguousarray(np.stack([getattr(c.qp, name) for c in controllers]))


def run_switched_loop(
    controllers: Sequence[RegionController],
    plant: CompiledPlant,
    schedule: LoopSchedule,
    *,
    dt: float,
    fixed_gain: bool = False,
) -> LoopResult:
    """Compiled closed loop on ``plant`` of controllers switched by a precomputed schedule.

    Parameters
    ----------
    controllers : sequence of RegionController
        Set up, ``solver="auto"``, same horizon, scaling and state bounds; their ``stats``
        are updated.
    plant : CompiledPlant
        The plant, its initial state and (for delays) the command held before the start;
        its actuator constants must be those for ``dt``.
    schedule : LoopSchedule
        Per sample θ, controller index and feedforward point; n + 1 samples.
    dt : float
        Sample time [s].
    fixed_gain : bool
        Apply the clipped unconstrained first-move gain instead of the MPC (the speed
        lower bound of the benchmark).

    Notes
    -----
    A sample whose QP the fast path cannot settle returns to Python, which solves it with
    the controller's OSQP workspace; the kernel then resumes from that sample (the plant
    state, delay lines and warm starts all live in the arrays passed in).
    """
    first = controllers[0]
    n1 = schedule.theta.shape[0]
    x_traj = np.zeros((n1, 4))
    x_traj[0] = plant.x0
    if plant.kind == PLANT_AIRPATH4:
        z_traj = x_traj
    else:
        z_traj = np.zeros((n1, plant.z0.shape[0]))
        z_traj[0] = plant.z0
    u_traj = np.zeros((n1, 3))
    codes = np.full(n1, -1, dtype=np.int8)
    iters = np.zeros(n1, dtype=np.int32)
    omega_ws = np.zeros(1)
    s_x, s_u = first.scaling.state, first.scaling.input
    con = first.state_bounds.constrained
    lo_abs = np.ascontiguousarray(first.state_bounds.lower[con])
    hi_abs = np.ascontiguousarray(first.state_bounds.upper[con])
    gain, state_gain, H_inv, Phi_c, Gamma_c, GH = (
        _stack(controllers, a)
        for a in ("gain", "state_gain", "H_inv", "Phi_c", "Gamma_c", "Gamma_c_H_inv")
    )
    warm = np.zeros((len(controllers), gain.shape[1] + 1), dtype=np.int64)
    u0 = np.ascontiguousarray(plant.u0, dtype=np.float64)
    const = np.ascontiguousarray(plant.const, dtype=np.float64)
    mode = MODE_FIXED_GAIN if fixed_gain else MODE_MPC
    caps = {c.multiplier_cap for c in controllers}
    if len(caps) != 1:
        raise InvalidInputError("switched controllers must share the slack penalty")
    cap = float(caps.pop())
    observer = offset_free_arrays(controllers, n1)
    on, *_, x_used, xr_used, ur_used = observer
    k = 0
    while k < n1:
        k = int(closed_loop_kernel(
            k, x_traj, u_traj, codes, iters, schedule.theta, schedule.region,
            schedule.x_ref, schedule.u_ref, dt, plant.kind, plant.params, z_traj, u0, const,
            omega_ws, s_x, s_u, gain, state_gain, H_inv, Phi_c, Gamma_c, con, lo_abs, hi_abs,
            mode, observer, cap, GH, warm,
        ))  # fmt: skip
        if k < n1:
            ctrl = controllers[int(schedule.region[k])]
            if on:
                x_k, x_r, u_r = x_used[k], xr_used[k], ur_used[k]
            else:
                x_k, x_r, u_r = x_traj[k], schedule.x_ref[k], schedule.u_ref[k]
            bounds = ctrl.bounds(x_r, u_r)
            U = ctrl.solve_scaled((x_k - x_r) / s_x, bounds)
            u_traj[k] = np.clip(u_r + s_u * U[:3], INPUT_LOWER, INPUT_UPPER)
            codes[k] = SAMPLE_OSQP
    if not fixed_gain:
        _count_fast_path(controllers, schedule.region, codes, iters)
    return LoopResult(x=x_traj, u=u_traj, codes=codes, z=z_traj)


def _count_fast_path(
    controllers: Sequence[RegionController],
    region: NDArray[np.int64],
    codes: NDArray[np.int8],
    iters: NDArray[np.int32],
) -> None:
    for j, ctrl in enumerate(controllers):
        mine = (region == j) & (codes != SAMPLE_OSQP)
        ctrl.stats.add_fast_path(
            n_unconstrained=int(np.count_nonzero(mine & (codes == FAST_UNCONSTRAINED))),
            n_box=int(np.count_nonzero(mine & (codes == FAST_BOX))),
            n_state_qp=int(np.count_nonzero(mine & (codes == FAST_STATE_QP))),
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
    plant: CompiledPlant | None = None,
) -> LoopResult:
    """Closed loop of one region's ``controller`` at constant θ, around the region's
    (x_ss, u_ss); see :func:`run_switched_loop` (n_steps + 1 samples).

    The plant is AirPath4 from ``x_start`` with ``params`` unless ``plant`` is given
    (then ``x_start`` and ``params`` are not used).
    """
    region = controller.region
    schedule = LoopSchedule.constant(
        np.asarray(theta, dtype=np.float64),
        np.asarray(region.x_ss, dtype=np.float64),
        np.asarray(region.u_ss, dtype=np.float64),
        n_steps + 1,
    )
    chosen = plant if plant is not None else CompiledPlant.airpath4(x_start, params)
    return run_switched_loop([controller], chosen, schedule, dt=dt, fixed_gain=fixed_gain)
