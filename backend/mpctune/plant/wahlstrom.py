"""`WahlstromEriksson`: the higher-fidelity air-path plant (model-mismatch check).

States (8): p_im, p_em [Pa], oxygen fractions X_Oim, X_Oem [-], turbo speed ω_t [rad/s],
EGR actuator states u_1, u_2 [%] and the VGT position [%].  Unlike AirPath4 the turbo
speed is dynamic (dω_t/dt = (P_tη_m − P_c)/(J_t·ω_t), limited to 100–200 000 rpm), the
compressor flow is the map flow at ω_t (solved together with the throttle), the EGR valve
has the two-time-constant overshoot dynamics ũ = K·u_1 − (K − 1)·u_2 and the VGT a first-
order lag, both after transport delays (τ_degr, τ_dvgt).  The EGR-rate output is
x_egr = W_egr/(W_c + W_egr).  The published model's saturations (turbo-speed limits, EGR
back-flow blocked, map floors) are kept and reported: :meth:`WahlstromEriksson.limits`,
:attr:`WahlstromErikssonSimulator.limits_seen` (:mod:`mpctune.plant.limits`).  Validation
against an independent implementation: ``docs/plant-model.md``.
"""

from __future__ import annotations

import bisect
import math

import numpy as np
from numba import njit
from scipy import optimize

from mpctune.errors import ConvergenceError
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.envelope import check_inputs, check_point, check_theta
from mpctune.plant.limits import OMEGA_MAX, OMEGA_MIN, ActiveLimits, active_limits
from mpctune.plant.parameters import (
    AFS,
    J_T,
    K_EGR,
    R_A,
    R_E,
    T_IM,
    TAU_EGR1,
    TAU_EGR2,
    TAU_VGT,
    V_EM,
    V_IM,
    X_OC,
    FloatArray,
    Parameters,
)
from mpctune.plant.simulator import check_dt
from mpctune.plant.steady import steady_state
from mpctune.plant.submodels import (
    PRESSURE_FLOOR,
    blade_speed_scale,
    compressor_flow,
    compressor_power,
    compressor_ratio,
    cylinder_flows,
    egr_flow,
    exhaust_temperature,
    turbine_flow,
    turbine_power,
)

MAX_SUBSTEP = 0.005  # s; the VGT lag (25 ms) is faster than AirPath4's modes


@njit(cache=True)
def compressor_flow_at(
    p_im: float, omega: float, u_thr: float, p: FloatArray, guess: float = -1.0
) -> float:
    """Compressor flow W_c [kg/s] at turbo speed ω consistent with the throttle drop.

    Solves W = W_c,map(ω, Π_c(p_im, W)); the map flow falls as the throttle-inlet pressure
    rises with W, so the root is unique in [1e-4, W_c,map(ω, p_im)].  With a ``guess``
    (the flow of the previous Runge–Kutta stage, > 0) a secant iteration from it usually
    converges in 3–4 map evaluations; otherwise, or when it does not converge, Illinois
    iteration on the bracket (9 evaluations).  Both stop at the same relative tolerance.
    """
    if guess > 1e-4:
        root = _secant_flow(p_im, omega, u_thr, p, guess)
        if root > 0.0:
            return root
    lo = 1e-4
    hi = compressor_flow(omega, compressor_ratio(p_im, 0.0, u_thr, p), p)
    f_lo = compressor_flow(omega, compressor_ratio(p_im, lo, u_thr, p), p) - lo
    f_hi = compressor_flow(omega, compressor_ratio(p_im, hi, u_thr, p), p) - hi
    if f_hi >= 0.0 or hi <= lo:
        return max(hi, lo)
    a, b, fa, fb = lo, hi, f_lo, f_hi
    for _ in range(200):
        c = b - fb * (b - a) / (fb - fa)
        fc = compressor_flow(omega, compressor_ratio(p_im, c, u_thr, p), p) - c
        if fc == 0.0:
            return c
        if fc * fb < 0.0:
            a, fa = b, fb
        else:
            fa *= 0.5
        b, fb = c, fc
        if abs(b - a) <= 1e-13 * abs(b):
            break
    return b


@njit(cache=True)
def _secant_flow(p_im: float, omega: float, u_thr: float, p: FloatArray, w0: float) -> float:
    """Secant iteration for :func:`compressor_flow_at` from ``w0``; −1 when it fails."""
    f0 = compressor_flow(omega, compressor_ratio(p_im, w0, u_thr, p), p) - w0
    w1 = w0 + f0  # the fixed-point step: the map's slope in W is small beside −1
    for _ in range(8):
        if w1 <= 1e-4:
            return -1.0
        f1 = compressor_flow(omega, compressor_ratio(p_im, w1, u_thr, p), p) - w1
        if f1 == 0.0 or abs(w1 - w0) <= 1e-13 * abs(w1):
            return w1
        if f1 == f0:
            return -1.0
        w0, w1, f0 = w1, w1 - f1 * (w1 - w0) / (f1 - f0), f1
    return -1.0


@njit(cache=True)
def we_rates(
    x: FloatArray,
    u_thr: float,
    u_egr: float,
    u_vgt: float,
    theta: FloatArray,
    p: FloatArray,
    out: FloatArray,
    w_guess: float = -1.0,
) -> tuple[float, float]:
    """ẋ of the 8-state model into ``out``; returns (W_c, W_egr) [kg/s].

    ``u_egr`` and ``u_vgt`` are the *delayed* commands [%]; ``u_thr`` acts at once;
    ``w_guess`` (optional, kg/s) starts the compressor-flow solve (:func:`compressor_flow_at`).
    """
    p_im, p_em, x_oim, x_oem, omega = x[0], x[1], x[2], x[3], x[4]
    u_valve = min(max(p[K_EGR] * x[5] - (p[K_EGR] - 1.0) * x[6], 0.0), 100.0)
    w_ei, w_f = cylinder_flows(p_im, theta[0], theta[1], p)
    w_eo = w_ei + w_f
    t_em = exhaust_temperature(p_im, p_em, w_f, w_eo, p)
    w_egr = egr_flow(p_im, p_em, t_em, u_valve, p)
    w_t, expansion = turbine_flow(p_em, t_em, min(max(x[7], 0.0), 100.0), p)
    w_c = compressor_flow_at(p_im, omega, u_thr, p, w_guess)
    pi_c = compressor_ratio(p_im, w_c, u_thr, p)
    p_t = turbine_power(omega, w_t, t_em, expansion, blade_speed_scale(t_em, expansion, p), p)
    d_omega = (p_t - compressor_power(w_c, pi_c, p)) / (p[J_T] * omega)
    if (omega <= OMEGA_MIN and d_omega < 0.0) or (omega >= OMEGA_MAX and d_omega > 0.0):
        d_omega = 0.0
    k_im = p[R_A] * p[T_IM] / p[V_IM]
    k_em = p[R_E] * t_em / p[V_EM]
    x_oe = (w_ei * x_oim - w_f * p[AFS] * p[X_OC]) / w_eo
    out[0] = k_im * (w_c + w_egr - w_ei)
    out[1] = k_em * (w_eo - w_t - w_egr)
    out[2] = k_im / max(p_im, PRESSURE_FLOOR) * ((x_oem - x_oim) * w_egr + (p[X_OC] - x_oim) * w_c)
    out[3] = k_em / max(p_em, PRESSURE_FLOOR) * (x_oe - x_oem) * w_eo
    out[4] = d_omega
    out[5] = (u_egr - x[5]) / p[TAU_EGR1]
    out[6] = (u_egr - x[6]) / p[TAU_EGR2]
    out[7] = (u_vgt - x[7]) / p[TAU_VGT]
    return w_c, w_egr


@njit(cache=True)
def we_step_kernel(
    x: FloatArray,
    u_thr: float,
    u_egr: float,
    u_vgt: float,
    theta: FloatArray,
    h: float,
    p: FloatArray,
) -> FloatArray:
    """One RK4 step of length ``h`` [s] with the (delayed) inputs held; returns x (8,)."""
    # Explicit loops, one scratch vector: the array expressions allocated a dozen
    # temporaries per call (same arithmetic, same order, so the same bits).
    k1, k2, k3, k4, tmp = np.empty(8), np.empty(8), np.empty(8), np.empty(8), np.empty(8)
    # Each stage's compressor flow starts the next stage's solve (the flows differ by
    # O(h)): about half the map evaluations of a cold solve, the same root to 1e-13.
    half = 0.5 * h
    w_c, _ = we_rates(x, u_thr, u_egr, u_vgt, theta, p, k1)
    for i in range(8):
        tmp[i] = x[i] + half * k1[i]
    w_c, _ = we_rates(tmp, u_thr, u_egr, u_vgt, theta, p, k2, w_c)
    for i in range(8):
        tmp[i] = x[i] + half * k2[i]
    w_c, _ = we_rates(tmp, u_thr, u_egr, u_vgt, theta, p, k3, w_c)
    for i in range(8):
        tmp[i] = x[i] + h * k3[i]
    we_rates(tmp, u_thr, u_egr, u_vgt, theta, p, k4, w_c)
    sixth = h / 6.0
    for i in range(8):
        tmp[i] = x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    tmp[4] = min(max(tmp[4], OMEGA_MIN), OMEGA_MAX)
    return tmp


class WahlstromEriksson:
    """The higher-fidelity Wahlström–Eriksson plant, simulated with its actuator dynamics.

    Parameters
    ----------
    params : Parameters, optional
        Model constants (default: the packaged set).
    """

    n_states = 8

    def __init__(self, params: Parameters | None = None) -> None:
        self._airpath = AirPath4(params)
        self.params = self._airpath.params
        self.vector = self._airpath.vector

    def flows(self, x: FloatArray, u_thr: float, theta: FloatArray) -> tuple[float, float]:
        """(W_c, W_egr) [kg/s] at state ``x`` (8,) with throttle ``u_thr`` [%]."""
        out = np.empty(8)
        w_c, w_egr = we_rates(x, u_thr, x[5], x[7], theta, self.vector, out)
        return float(w_c), float(w_egr)

    def limits(self, x: FloatArray, u_thr: float, theta: FloatArray) -> ActiveLimits:
        """Saturations of the sub-models active at state ``x`` (8,) with throttle ``u_thr``."""
        w_c = compressor_flow_at(x[0], x[4], u_thr, self.vector)
        pi_c = compressor_ratio(x[0], w_c, u_thr, self.vector)
        u_valve = min(max(self.params.K_egr * x[5] - (self.params.K_egr - 1.0) * x[6], 0.0), 100.0)
        u_vgt = min(max(x[7], 0.0), 100.0)
        return active_limits(x[0], x[1], x[4], w_c, pi_c, u_valve, u_vgt, theta, self.vector)

    def steady_state(self, u: object, theta: object) -> FloatArray:
        """Equilibrium state (8,) at constant inputs ``u`` [% open] and θ.

        Starts from AirPath4's equilibrium (the same operating point: AirPath4's W_c* is
        this model's map flow at the balancing turbo speed) and polishes the five
        physical states with a root solve.
        """
        uv, tv = check_inputs(u), check_theta(theta)
        base = steady_state(self._airpath, uv, tv)
        x = np.array([base.x[0], base.x[1], 0.2, 0.1, 8000.0, uv[1], uv[1], uv[2]])
        x[4] = self._balance_speed(x, uv[0], tv)
        x[2], x[3] = self._oxygen(x, uv[0], tv)
        scale = np.array([1e5, 1e5, 0.1, 0.1, 1e4])

        def residual(z: FloatArray) -> FloatArray:
            xx = x.copy()
            xx[:5] = z * scale
            out = np.empty(8)
            we_rates(xx, uv[0], uv[1], uv[2], tv, self.vector, out)
            res: FloatArray = out[:5] * np.array([1e-6, 1e-6, 1.0, 1.0, 1e-3])
            return res

        sol = optimize.root(residual, x[:5] / scale, method="hybr", options={"xtol": 1e-12})
        if not sol.success or np.max(np.abs(residual(sol.x))) > 1e-8:
            raise ConvergenceError(f"WahlstromEriksson: no steady state at u={uv}, theta={tv}")
        x[:5] = sol.x * scale
        return x

    def _balance_speed(self, x: FloatArray, u_thr: float, theta: FloatArray) -> float:
        def surplus(omega: float) -> float:
            xx = x.copy()
            xx[4] = omega
            out = np.empty(8)
            we_rates(xx, u_thr, x[5], x[7], theta, self.vector, out)
            return float(out[4] * omega)

        grid = np.geomspace(300.0, 16000.0, 40)
        values = np.array([surplus(w) for w in grid])
        down = np.flatnonzero((values[:-1] > 0) & (values[1:] <= 0))
        if down.size == 0:
            return float(grid[-1] if values[-1] > 0 else grid[0])
        k = int(down[0])
        return float(optimize.brentq(surplus, grid[k], grid[k + 1], xtol=1e-9))

    def _oxygen(self, x: FloatArray, u_thr: float, theta: FloatArray) -> tuple[float, float]:
        """Steady X_Oim, X_Oem from the two linear oxygen balances."""
        w_c, w_egr = self.flows(x, u_thr, theta)
        p = self.params
        w_ei, w_f = cylinder_flows(x[0], theta[0], theta[1], self.vector)
        w_eo = w_ei + w_f
        # X_Oem = (W_ei·X_Oim − W_f·AFs·X_Oc)/W_eo ; X_Oim·(W_egr + W_c) = W_egr·X_Oem + W_c·X_Oc
        a = np.array([[w_egr + w_c, -w_egr], [-w_ei / w_eo, 1.0]])
        b = np.array([w_c * p.X_Oc, -w_f * p.AFs * p.X_Oc / w_eo])
        x_oim, x_oem = np.linalg.solve(a, b)
        return float(x_oim), float(x_oem)

    def simulator(self, u0: object, theta0: object) -> WahlstromErikssonSimulator:
        """A stateful simulator at the steady state for ``u0`` at ``theta0``."""
        uv, tv = check_inputs(u0), check_theta(theta0)
        return WahlstromErikssonSimulator(self, self.steady_state(uv, tv), uv, tv)


class WahlstromErikssonSimulator:
    """Stateful simulation of :class:`WahlstromEriksson` with actuator transport delays.

    Commands given to :meth:`make_step` at time t act on the EGR valve from t + τ_degr
    and on the VGT from t + τ_dvgt; before the start the initial inputs ``u0`` held.
    """

    def __init__(
        self, plant: WahlstromEriksson, x0: FloatArray, u0: FloatArray, theta0: FloatArray
    ) -> None:
        self.plant = plant
        self._x = x0.copy()
        self._t = 0.0
        self._times: list[float] = [-math.inf]
        self._commands: list[FloatArray] = [u0.copy()]
        self._u_thr = float(u0[0])
        self._theta = theta0.copy()
        self._limits_seen: dict[str, float] = {}
        self._note_limits()

    def _note_limits(self) -> None:
        for name in self.plant.limits(self._x, self._u_thr, self._theta).names():
            self._limits_seen.setdefault(name, self._t)

    @property
    def limits_seen(self) -> dict[str, float]:
        """Saturations active at some sample so far: name → first time [s] (see
        :class:`~mpctune.plant.limits.ActiveLimits`; ``egr_choked`` is physical, the rest
        mark where a result leans on a clip of the published model)."""
        return dict(self._limits_seen)

    def _command_at(self, t: float) -> FloatArray:
        return self._commands[bisect.bisect_right(self._times, t + 1e-12) - 1]

    @property
    def state(self) -> FloatArray:
        """The full 8-state vector."""
        return self._x.copy()

    @property
    def mpc_state(self) -> FloatArray:
        """(p_im [Pa], p_em [Pa], W_c [kg/s], x_egr [-]) with x_egr = W_egr/(W_c + W_egr)."""
        w_c, w_egr = self.plant.flows(self._x, self._u_thr, self._theta)
        return np.array([self._x[0], self._x[1], w_c, w_egr / (w_c + w_egr)])

    @property
    def outputs(self) -> FloatArray:
        """(p_im [Pa], x_egr [-])."""
        s = self.mpc_state
        return np.array([s[0], s[3]])

    @property
    def time(self) -> float:
        return self._t

    def make_step(self, u: object, theta: object, dt: float) -> FloatArray:
        """Apply command ``u`` [%] at the current time, hold θ for ``dt`` [s]; mpc_state."""
        _, uv, tv = check_point(self._x[:4], u, theta)
        dt = check_dt(dt)
        self._times.append(self._t)
        self._commands.append(uv.copy())
        self._u_thr, self._theta = float(uv[0]), tv
        p = self.plant.params
        n_sub = max(1, math.ceil(dt / MAX_SUBSTEP - 1e-9))
        h = dt / n_sub
        for k in range(n_sub):
            s = self._t + k * h
            u_egr = float(self._command_at(s - p.tau_degr)[1])
            u_vgt = float(self._command_at(s - p.tau_dvgt)[2])
            self._x = we_step_kernel(self._x, uv[0], u_egr, u_vgt, tv, h, self.plant.vector)
        self._t += dt
        self._prune(max(p.tau_degr, p.tau_dvgt) + dt)
        self._note_limits()
        return self.mpc_state

    def _prune(self, horizon: float) -> None:
        """Forget commands no delayed lookup can reach any more."""
        cutoff = self._t - horizon - 1e-9
        while len(self._times) > 2 and self._times[1] <= cutoff:
            del self._times[0]
            del self._commands[0]
