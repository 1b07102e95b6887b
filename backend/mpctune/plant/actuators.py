"""Compiled actuator dynamics: transport delays as a command buffer, exact first-order lags.

A closed loop issues one command u_k [% open] per sample k, held over [k·dt, (k+1)·dt).
The plants integrate each sample in ``n_sub`` equal sub-steps of h = dt / n_sub; a command
delayed by m sub-steps reaches the plant ``m`` sub-steps after it was issued.  The command
history is the closed loop's own input trajectory ``u_hist`` (rows 0 … k), so the delay
line needs no state of its own and survives the loop's re-entries from Python.

Two plants use it:

* :func:`variant_advance` — AirPath4 with EGR/VGT transport delays and first-order actuator
  lags (the perturbed design models of :mod:`mpctune.plant.plantset`).  The lag states are
  integrated exactly (exponential response to the held delayed command) and enter RK4 at
  the stage times, so a variant with no lag and no delay reproduces
  :func:`~mpctune.plant.airpath4_kernels.step_kernel` bit for bit.
* :func:`we_advance` / :func:`we_mpc_state` — the higher-fidelity
  :class:`~mpctune.plant.wahlstrom.WahlstromEriksson` with its delays τ_degr, τ_dvgt, the
  same arithmetic as :class:`~mpctune.plant.wahlstrom.WahlstromErikssonSimulator`.

The actuator constants travel as one float vector (:data:`N_ACTUATOR_CONST` entries):
``[n_sub, m_egr, m_vgt, egr_lag_s, vgt_lag_s]`` (:func:`actuator_constants`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mpctune.errors import InvalidInputError
from mpctune.plant.airpath4_kernels import rhs_kernel
from mpctune.plant.parameters import FloatArray
from mpctune.plant.wahlstrom import we_rates, we_step_kernel

#: Layout of the actuator-constant vector.
N_SUB, M_EGR, M_VGT, LAG_EGR, LAG_VGT = range(5)
N_ACTUATOR_CONST = 5
#: Finest sub-step a delay may ask for [s] (a delay off this grid rounds up to it).
MIN_SUBSTEP = 1e-3


def delay_substeps(delay_s: float, h: float) -> int:
    """Sub-steps m of length ``h`` [s] after which a command issued at t acts.

    The command acts from the first sub-step start s with s ≥ t + delay (up to 1e-9 of a
    sub-step, so a delay on the grid is not pushed one sub-step late by rounding).
    """
    return max(0, math.ceil(delay_s / h - 1e-9))


def actuator_substeps(dt: float, max_substep: float, delays: tuple[float, ...]) -> int:
    """Sub-steps per sample: the fewest with h ≤ ``max_substep`` that put every delay on
    the sub-step grid, else the finest (h ≥ :data:`MIN_SUBSTEP`)."""
    base = max(1, math.ceil(dt / max_substep - 1e-9))
    finest = max(base, math.ceil(dt / MIN_SUBSTEP - 1e-9))
    for n_sub in range(base, finest + 1):
        h = dt / n_sub
        if all(abs(d / h - round(d / h)) <= 1e-9 for d in delays):
            return n_sub
    return finest


def actuator_constants(
    dt: float,
    n_sub: int,
    egr_delay_s: float,
    vgt_delay_s: float,
    egr_lag_s: float = 0.0,
    vgt_lag_s: float = 0.0,
) -> FloatArray:
    """The actuator-constant vector (N_ACTUATOR_CONST,) for a sample time ``dt`` [s]."""
    if not (math.isfinite(dt) and dt > 0.0) or n_sub < 1:
        raise InvalidInputError(f"need dt > 0 [s] and n_sub >= 1, got {dt}, {n_sub}")
    h = dt / n_sub
    return np.array(
        [
            float(n_sub),
            float(delay_substeps(egr_delay_s, h)),
            float(delay_substeps(vgt_delay_s, h)),
            float(egr_lag_s),
            float(vgt_lag_s),
        ]
    )


@njit(cache=True)
def delayed_command(
    u_hist: FloatArray, u0: FloatArray, k: int, j: int, n_sub: int, m: int, col: int
) -> float:
    """Input ``col`` reaching the plant in sub-step ``j`` of sample ``k`` after ``m`` sub-steps
    of delay: a row of ``u_hist`` (n, 3), or ``u0`` (3,) (held before the start)."""
    g = k * n_sub + j - m
    if g < 0:
        return float(u0[col])
    return float(u_hist[g // n_sub, col])


@njit(cache=True)
def lag_stages(a: float, target: float, lag_s: float, h: float) -> tuple[float, float, float]:
    """Position of a first-order lag at 0, h/2 and h [s] into a sub-step (exact).

    ``a`` is the position at the sub-step start and ``target`` the command held over it; a
    zero lag follows the command at once.
    """
    if lag_s <= 0.0:
        return target, target, target
    return (
        a,
        target + (a - target) * math.exp(-0.5 * h / lag_s),
        target + (a - target) * math.exp(-h / lag_s),
    )


@njit(cache=True)
def variant_advance(
    z: FloatArray,
    k: int,
    u_hist: FloatArray,
    u0: FloatArray,
    theta: FloatArray,
    dt: float,
    p: FloatArray,
    const: FloatArray,
    omega_ws: FloatArray,
) -> FloatArray:
    """One sample of AirPath4 behind delayed, lagged EGR and VGT actuators.

    Parameters
    ----------
    z : ndarray, shape (6,)
        AirPath4 state (4,) then the EGR and VGT positions [% open].
    k : int
        Sample index; ``u_hist[k]`` is the command held over this sample.
    u_hist : ndarray, shape (n, 3)
        Commands [% open] of samples 0 … k (later rows are not read).
    u0 : ndarray, shape (3,)
        Command held before sample 0.
    theta : ndarray, shape (2,)
        Operating point, held.
    dt : float
        Sample time [s].
    p : ndarray
        Packed AirPath4 parameters.
    const : ndarray, shape (N_ACTUATOR_CONST,)
        :func:`actuator_constants`.
    omega_ws : ndarray, shape (1,)
        Turbo-speed warm start, read and updated (as in ``step_kernel``).

    Returns
    -------
    ndarray, shape (6,)
        The state after ``dt``.  The throttle acts at once.
    """
    n_sub, m_egr, m_vgt = int(const[N_SUB]), int(const[M_EGR]), int(const[M_VGT])
    h = dt / n_sub
    xs = z[:4].copy()
    a_egr, a_vgt = z[4], z[5]
    u1, u2, u4 = np.empty(3), np.empty(3), np.empty(3)
    tmp, k1, k2, k3, k4 = np.empty(4), np.empty(4), np.empty(4), np.empty(4), np.empty(4)
    u1[0] = u2[0] = u4[0] = u_hist[k, 0]
    omega = omega_ws[0]
    for j in range(n_sub):
        e_cmd = delayed_command(u_hist, u0, k, j, n_sub, m_egr, 1)
        v_cmd = delayed_command(u_hist, u0, k, j, n_sub, m_vgt, 2)
        u1[1], u2[1], u4[1] = lag_stages(a_egr, e_cmd, const[LAG_EGR], h)
        u1[2], u2[2], u4[2] = lag_stages(a_vgt, v_cmd, const[LAG_VGT], h)
        # RK4 as in step_kernel, with the actuator positions at the stage times.
        omega = rhs_kernel(xs, u1, theta, p, omega, k1)
        for i in range(4):
            tmp[i] = xs[i] + 0.5 * h * k1[i]
        omega = rhs_kernel(tmp, u2, theta, p, omega, k2)
        for i in range(4):
            tmp[i] = xs[i] + 0.5 * h * k2[i]
        omega = rhs_kernel(tmp, u2, theta, p, omega, k3)
        for i in range(4):
            tmp[i] = xs[i] + h * k3[i]
        omega = rhs_kernel(tmp, u4, theta, p, omega, k4)
        for i in range(4):
            xs[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        a_egr, a_vgt = u4[1], u4[2]
    omega_ws[0] = omega
    out = np.empty(6)
    out[:4] = xs
    out[4], out[5] = a_egr, a_vgt
    return out


@njit(cache=True)
def we_advance(
    z: FloatArray,
    k: int,
    u_hist: FloatArray,
    u0: FloatArray,
    theta: FloatArray,
    dt: float,
    p: FloatArray,
    const: FloatArray,
) -> FloatArray:
    """One sample of the higher-fidelity plant (8 states) with its EGR/VGT delays.

    The arguments are those of :func:`variant_advance` (``z`` of shape (8,)); the delays in
    ``const`` are τ_degr and τ_dvgt in sub-steps, the lags are the model's own states.
    Same sub-steps and arithmetic as ``WahlstromErikssonSimulator.make_step``.
    """
    n_sub, m_egr, m_vgt = int(const[N_SUB]), int(const[M_EGR]), int(const[M_VGT])
    h = dt / n_sub
    u_thr = float(u_hist[k, 0])
    zs = z
    for j in range(n_sub):
        u_egr = delayed_command(u_hist, u0, k, j, n_sub, m_egr, 1)
        u_vgt = delayed_command(u_hist, u0, k, j, n_sub, m_vgt, 2)
        zs = we_step_kernel(zs, u_thr, u_egr, u_vgt, theta, h, p)
    return zs


@njit(cache=True)
def we_mpc_state(
    z: FloatArray, u_thr: float, theta: FloatArray, p: FloatArray, out: FloatArray
) -> None:
    """The MPC's state (p_im, p_em, W_c, x_egr) of the 8-state ``z`` into ``out`` (4,).

    ``u_thr`` [%] is the throttle last commanded and ``theta`` the operating point last held
    (as ``WahlstromErikssonSimulator.mpc_state``); x_egr = W_egr/(W_c + W_egr).
    """
    rates = np.empty(8)
    w_c, w_egr = we_rates(z, u_thr, z[5], z[7], theta, p, rates)
    out[0], out[1], out[2] = z[0], z[1], w_c
    out[3] = w_egr / (w_c + w_egr)
