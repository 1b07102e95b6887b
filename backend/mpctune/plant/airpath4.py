"""`AirPath4`: the paper's four-state air-path model and its compiled kernels.

States x = (p_im [Pa], p_em [Pa], W_c [kg/s], F_egr [-]), inputs u = (u_thr, u_egr, u_vgt)
[% open], operating point θ = (n_e [rpm], u_δ [mg/cycle/cylinder]), outputs
y = (p_im, F_egr).  The compressor flow relaxes with τ_tc toward W_c*, the flow at the
turbo speed balancing turbine and compressor power (:mod:`mpctune.plant.turbo`).

The kernels (:func:`rhs_kernel`, :func:`step_kernel`, :func:`rhs_batch_kernel`) are numba
``njit`` functions that other compiled code may call directly with the packed parameter
vector of :func:`~mpctune.plant.parameters.params_vector`; :class:`AirPath4` wraps them with
argument checks.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from mpctune.errors import InvalidInputError
from mpctune.plant.envelope import (
    check_batch,
    check_inputs_batch,
    check_point,
    check_state,
    check_theta_batch,
)
from mpctune.plant.parameters import (
    MAX_SUBSTEP,
    R_A,
    R_E,
    T_IM,
    TAU_TC,
    V_EM,
    V_IM,
    FloatArray,
    Parameters,
    load_parameters,
    params_vector,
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

if TYPE_CHECKING:
    from mpctune.plant.simulator import AirPath4Simulator

__all__ = [
    "AirPath4",
    "params_vector",
    "rhs_batch_kernel",
    "rhs_kernel",
    "step_kernel",
]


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


class AirPath4:
    """The paper's four-state nonlinear air-path model (Wahlström–Eriksson sub-models).

    Parameters
    ----------
    params : Parameters, optional
        Model constants; default :func:`~mpctune.plant.parameters.load_parameters`.

    Examples
    --------
    >>> plant = AirPath4()
    >>> x = plant.step([146e3, 160e3, 0.25, 0.06], [100, 80, 75], [1500, 110], 0.02)
    >>> x.shape
    (4,)
    """

    n_states = 4
    n_inputs = 3
    n_outputs = 2

    def __init__(self, params: Parameters | None = None) -> None:
        self.params = load_parameters() if params is None else params
        self.vector = params_vector(self.params)
        self._omega_ws = np.zeros(1)

    def rhs(self, x: object, u: object, theta: object) -> FloatArray:
        """ẋ = f(x, u, θ); shapes (4,), (3,), (2,) → (4,) in Pa/s, Pa/s, kg/s², 1/s."""
        xv, uv, tv = check_point(x, u, theta)
        out = np.empty(4)
        self._omega_ws[0] = rhs_kernel(xv, uv, tv, self.vector, self._omega_ws[0], out)
        return out

    def rhs_batch(self, X: object, U: object, Theta: object) -> FloatArray:
        """Row-wise :meth:`rhs` of X (n, 4), U (n, 3), Theta (n, 2) → (n, 4)."""
        xb, ub, tb = check_batch(X, 4, "X"), check_batch(U, 3, "U"), check_batch(Theta, 2, "Theta")
        if not xb.shape[0] == ub.shape[0] == tb.shape[0]:
            raise InvalidInputError(
                f"X, U, Theta need the same number of rows, got {xb.shape}, {ub.shape}, {tb.shape}"
            )
        check_theta_batch(tb)
        check_inputs_batch(ub)
        out = np.empty_like(xb)
        rhs_batch_kernel(xb, ub, tb, self.vector, out)
        return out

    def output(self, x: object, u: object, theta: object) -> FloatArray:
        """y = h(x, u, θ) = (p_im [Pa], F_egr [-]), shape (2,)."""
        xv = check_state(x)
        return np.array([xv[0], xv[3]])

    def step(self, x: object, u: object, theta: object, dt: float) -> FloatArray:
        """State after ``dt`` [s] with u, θ held (RK4 sub-steps ≤ ``max_substep``), (4,)."""
        xv, uv, tv = check_point(x, u, theta)
        if not (math.isfinite(dt) and dt > 0.0):
            raise InvalidInputError(f"time step dt must be positive and finite [s], got {dt}")
        x_next: FloatArray = step_kernel(xv, uv, tv, float(dt), self.vector, self._omega_ws)
        if not np.all(np.isfinite(x_next)):
            raise InvalidInputError(f"integration diverged from x={xv.tolist()} with u={uv}")
        return x_next

    def simulator(self, u0: object, theta0: object) -> AirPath4Simulator:
        """A stateful simulator started at the steady state for inputs ``u0`` at ``theta0``."""
        from mpctune.plant.simulator import AirPath4Simulator
        from mpctune.plant.steady import steady_state

        return AirPath4Simulator(self, steady_state(self, u0, theta0).x)

    def simulate(self, x0: object, u: object, theta: object, dt: float, n_steps: int) -> FloatArray:
        """Trajectory at constant u, θ: states at k·dt, k = 0..n_steps, shape (n_steps+1, 4)."""
        xv, uv, tv = check_point(x0, u, theta)
        traj: FloatArray = simulate_kernel(xv, uv, tv, float(dt), int(n_steps), self.vector)
        return traj
