"""AirPath4's compiled dynamics: ẋ = f(x, u, θ), one RK4 interval, a constant-input run.

The kernels are numba ``njit`` functions of the packed parameter vector of
:func:`~mpctune.plant.parameters.params_vector`, so other compiled code (the closed loop, the
actuator variants) may call them directly; :class:`~mpctune.plant.airpath4.AirPath4` wraps
them with argument checks.  They live apart from the class so that the steady-state solver
and the simulators can use them without importing the class (which uses both).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from numba import njit

from mpctune.plant.parameters import (
    MAX_SUBSTEP,
    R_A,
    R_E,
    T_IM,
    TAU_TC,
    V_EM,
    V_IM,
    FloatArray,
)
from mpctune.plant.submodels import (
    PRESSURE_FLOOR,
    blade_speed_scale,
    compressor_head,
    compressor_map_flow,
    compressor_ratio,
    cylinder_flows,
    egr_flow,
    exhaust_temperature,
    turbine_flow,
)
from mpctune.plant.turbo import balance_speed

__all__ = [
    "PackedPlant",
    "rhs_batch_kernel",
    "rhs_kernel",
    "simulate_kernel",
    "step_kernel",
]


class PackedPlant(Protocol):
    """A plant whose dynamics are these kernels of its packed parameter vector
    (:class:`~mpctune.plant.airpath4.AirPath4` and its scaled variants)."""

    @property
    def vector(self) -> FloatArray:
        """Packed parameters, shape (N_PARAMS,) (:func:`params_vector`)."""
        ...


@njit(cache=True)
def rhs_kernel(
    x: FloatArray,
    u: FloatArray,
    theta: FloatArray,
    p: FloatArray,
    omega_guess: float,
    out: FloatArray,
) -> float:
    """Evaluate ẋ = f(x, u, θ) of AirPath4 into ``out``.

    Parameters
    ----------
    x : ndarray, shape (4,)
        State (p_im [Pa], p_em [Pa], W_c [kg/s], F_egr [-]).
    u : ndarray, shape (3,)
        Inputs (u_thr, u_egr, u_vgt) [% open].
    theta : ndarray, shape (2,)
        Operating point (n_e [rpm], u_δ [mg/cycle/cylinder]).
    p : ndarray, shape (N_PARAMS,)
        Packed parameters (:func:`~mpctune.plant.parameters.params_vector`).
    omega_guess : float
        Warm start for the turbo-speed root [rad/s]; 0 for a cold start.
    out : ndarray, shape (4,)
        Receives ẋ (Pa/s, Pa/s, kg/s², 1/s).

    Returns
    -------
    float
        The balancing turbo speed ω* [rad/s] (pass it back as the next warm start).
    """
    p_im = x[0]
    p_em = x[1]
    w_c = x[2]
    w_ei, w_f = cylinder_flows(p_im, theta[0], theta[1], p)
    w_eo = w_ei + w_f
    t_em = exhaust_temperature(p_im, p_em, w_f, w_eo, p)
    w_egr = egr_flow(p_im, p_em, t_em, u[1], p)
    w_t, expansion = turbine_flow(p_em, t_em, u[2], p)
    head, chi2 = compressor_head(compressor_ratio(p_im, w_c, u[0], p), p)
    bsr_scale = blade_speed_scale(t_em, expansion, p)
    omega = balance_speed(w_t, t_em, expansion, bsr_scale, head, chi2, p, omega_guess)
    w_c_star = compressor_map_flow(omega, head, p)
    k_im = p[R_A] * p[T_IM] / p[V_IM]
    out[0] = k_im * (w_c + w_egr - w_ei)
    out[1] = p[R_E] * t_em / p[V_EM] * (w_eo - w_t - w_egr)
    out[2] = (w_c_star - w_c) / p[TAU_TC]
    out[3] = k_im / max(p_im, PRESSURE_FLOOR) * (w_egr * (1.0 - x[3]) - w_c * x[3])
    return omega


@njit(cache=True)
def rhs_batch_kernel(
    X: FloatArray, U: FloatArray, Theta: FloatArray, p: FloatArray, out: FloatArray
) -> None:
    """Evaluate :func:`rhs_kernel` for each row of X (n, 4), U (n, 3), Theta (n, 2) into
    ``out`` (n, 4); each row's root solve is warm-started from the previous row's."""
    omega = 0.0
    for i in range(X.shape[0]):
        omega = rhs_kernel(X[i], U[i], Theta[i], p, omega, out[i])


@njit(cache=True)
def step_kernel(
    x: FloatArray,
    u: FloatArray,
    theta: FloatArray,
    dt: float,
    p: FloatArray,
    omega_ws: FloatArray,
) -> FloatArray:
    """Advance AirPath4 by one zero-order-hold interval with fixed-step RK4.

    Signature (numba, all float64): ``step_kernel(x[4], u[3], theta[2], dt, p[N_PARAMS],
    omega_ws[1]) -> x_next[4]``.  ``dt`` [s] is split into ``ceil(dt / max_substep)`` equal
    RK4 sub-steps (≤ 10 ms by default); u and θ are held constant over ``dt``.
    ``omega_ws[0]`` is the turbo-speed warm start [rad/s], read and updated in place
    (initialise it with 0.0 and keep it across calls of one trajectory).  ``x`` is not
    modified; a new array is returned.
    """
    n_sub = max(1, math.ceil(dt / p[MAX_SUBSTEP] - 1e-9))
    h = dt / n_sub
    xs = x.copy()
    tmp = np.empty(4)
    k1 = np.empty(4)
    k2 = np.empty(4)
    k3 = np.empty(4)
    k4 = np.empty(4)
    omega = omega_ws[0]
    for _ in range(n_sub):
        omega = rhs_kernel(xs, u, theta, p, omega, k1)
        for j in range(4):
            tmp[j] = xs[j] + 0.5 * h * k1[j]
        omega = rhs_kernel(tmp, u, theta, p, omega, k2)
        for j in range(4):
            tmp[j] = xs[j] + 0.5 * h * k2[j]
        omega = rhs_kernel(tmp, u, theta, p, omega, k3)
        for j in range(4):
            tmp[j] = xs[j] + h * k3[j]
        omega = rhs_kernel(tmp, u, theta, p, omega, k4)
        for j in range(4):
            xs[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    omega_ws[0] = omega
    return xs


@njit(cache=True)
def simulate_kernel(
    x0: FloatArray,
    u: FloatArray,
    theta: FloatArray,
    dt: float,
    n_steps: int,
    p: FloatArray,
) -> FloatArray:
    """States after 0, 1, ..., n_steps intervals of ``dt`` [s] at constant u, θ; (n+1, 4)."""
    traj = np.empty((n_steps + 1, 4))
    traj[0] = x0
    omega_ws = np.zeros(1)
    for k in range(n_steps):
        traj[k + 1] = step_kernel(traj[k], u, theta, dt, p, omega_ws)
    return traj
