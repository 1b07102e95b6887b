"""Steady states of AirPath4: for given inputs, and the feedforward for a given reference.

:func:`steady_state` settles the plant by simulation (which finds the stable equilibrium
the real engine would reach) and polishes the result with a Newton-type root solve.
:func:`feedforward` solves 0 = f(x, u, θ), r = h(x, u, θ) within the input bounds; the one
remaining degree of freedom is resolved by minimising ‖(u − u_nom(θ))/10 %‖² (plant spec).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from mpctune.errors import ConvergenceError, InvalidInputError, UnreachableReferenceError
from mpctune.plant.airpath4 import AirPath4, rhs_kernel, simulate_kernel
from mpctune.plant.envelope import INPUT_LOWER, INPUT_UPPER, as_vector, check_inputs, check_theta
from mpctune.plant.nominal import u_nominal
from mpctune.plant.parameters import P_AMB, R_A, T_IM, TAU_TC, V_IM, FloatArray

_STATE_SCALE = np.array([1e5, 1e5, 0.1, 0.1])  # Pa, Pa, kg/s, - : typical magnitudes
_U_SCALE = 10.0  # % : the spec's input scaling for the feedforward objective
_RESIDUAL_TOL = 1e-9  # scaled residual (kg/s-equivalent) accepted as steady
_SETTLE_TIME = 4.0  # s of simulation before the Newton polish


@dataclass(frozen=True)
class SteadyState:
    """An equilibrium of the plant.

    Attributes
    ----------
    x : ndarray, shape (4,)
        State (p_im [Pa], p_em [Pa], W_c [kg/s], F_egr [-]).
    u : ndarray, shape (3,)
        Inputs (u_thr, u_egr, u_vgt) [% open].
    y : ndarray, shape (2,)
        Outputs (p_im [Pa], F_egr [-]).
    theta : ndarray, shape (2,)
        Operating point (n_e [rpm], u_δ [mg/cycle]).
    """

    x: FloatArray
    u: FloatArray
    y: FloatArray
    theta: FloatArray


def residual_scale(p: FloatArray) -> FloatArray:
    """Divisors turning ẋ into comparable kg/s-equivalent residuals, shape (4,)."""
    k_im = p[R_A] * p[T_IM] / p[V_IM]
    return np.array([k_im, k_im, 1.0 / p[TAU_TC], k_im / p[P_AMB]])


def scaled_rates(
    plant: AirPath4, x: FloatArray, u: FloatArray, theta: FloatArray, guess: float = 0.0
) -> FloatArray:
    """ẋ divided by :func:`residual_scale` (no argument checks: internal solves), (4,)."""
    out = np.empty(4)
    rhs_kernel(x, u, theta, plant.vector, guess, out)
    scaled: FloatArray = out / residual_scale(plant.vector)
    return scaled


def _polish(plant: AirPath4, x0: FloatArray, u: FloatArray, theta: FloatArray) -> FloatArray:
    def fun(z: FloatArray) -> FloatArray:
        return scaled_rates(plant, z * _STATE_SCALE, u, theta)

    sol = optimize.root(fun, x0 / _STATE_SCALE, method="hybr", options={"xtol": 1e-13})
    x: FloatArray = sol.x * _STATE_SCALE
    return x


def steady_state(
    plant: AirPath4 | None, u: object, theta: object, *, x_guess: object | None = None
) -> SteadyState:
    """Equilibrium of ``plant`` (default AirPath4) at constant inputs ``u`` and ``theta``.

    Parameters
    ----------
    plant : AirPath4 or None
    u : array_like, shape (3,)
        Inputs [% open], inside the actuator ranges.
    theta : array_like, shape (2,)
        Operating point (n_e [rpm], u_δ [mg/cycle]) in the validated envelope.
    x_guess : array_like, shape (4,), optional
        Starting state of the settling simulation; default slightly above ambient.

    Returns
    -------
    SteadyState

    Raises
    ------
    OutOfEnvelopeError
        θ or u outside the validated envelope.
    ConvergenceError
        No equilibrium found (residual above tolerance).

    Examples
    --------
    >>> ss = steady_state(None, [100, 80, 75], [1500, 110])
    >>> round(ss.y[0] / 1e3)
    146
    """
    plant = AirPath4() if plant is None else plant
    uv, tv = check_inputs(u), check_theta(theta)
    p_amb = plant.vector[P_AMB]
    x0 = (
        np.array([1.2 * p_amb, 1.3 * p_amb, 0.1, 0.05])
        if x_guess is None
        else as_vector(x_guess, 4, "x_guess")
    )
    settle_steps = int(_SETTLE_TIME / 0.01)
    for _attempt in range(3):
        x_sim = simulate_kernel(x0, uv, tv, 0.01, settle_steps, plant.vector)[-1]
        x = _polish(plant, x_sim, uv, tv)
        if np.all(np.isfinite(x)) and _is_steady(plant, x, uv, tv):
            return SteadyState(x=x, u=uv, y=np.array([x[0], x[3]]), theta=tv)
        x0 = x_sim
    raise ConvergenceError(f"no steady state found for u={uv.tolist()} at theta={tv.tolist()}")


def _is_steady(plant: AirPath4, x: FloatArray, u: FloatArray, theta: FloatArray) -> bool:
    return bool(x[0] > 0 and x[1] > 0 and np.max(np.abs(scaled_rates(plant, x, u, theta))) < 1e-9)


def check_reference(reference: object) -> FloatArray:
    """Validate r = (p_im,ref [Pa], F_egr,ref [-]); returns it as an array."""
    r = as_vector(reference, 2, "reference r=(p_im [Pa], F_egr [-])")
    if not 2.0e4 <= r[0] <= 6.0e5:
        raise InvalidInputError(f"boost reference p_im = {r[0]:g} Pa is outside [2e4, 6e5] Pa")
    if not -1e-9 <= r[1] < 1.0:
        raise InvalidInputError(f"EGR-rate reference F_egr = {r[1]:g} is outside [0, 1)")
    return r


def feedforward(
    reference: object,
    theta: object,
    *,
    plant: AirPath4 | None = None,
    u_nom: object | None = None,
) -> SteadyState:
    """Steady-state feedforward (x_r*, u_r*) producing ``reference`` at ``theta``.

    Solves 0 = f(x, u, θ) and (x_1, x_4) = r with INPUT_LOWER ≤ u ≤ INPUT_UPPER, minimising
    ‖(u − u_nom)/10 %‖² over the remaining degree of freedom (SLSQP), then polishes the
    equations with minimum-norm Gauss–Newton steps on the inputs off their bounds.

    Parameters
    ----------
    reference : array_like, shape (2,)
        (p_im,ref [Pa], F_egr,ref [-]).
    theta : array_like, shape (2,)
        Operating point (n_e [rpm], u_δ [mg/cycle]).
    plant : AirPath4, optional
    u_nom : array_like, shape (3,), optional
        Preferred inputs [%]; default :func:`~mpctune.plant.nominal.u_nominal` (θ).

    Returns
    -------
    SteadyState
        ``y`` equals ``reference`` to solver precision.

    Raises
    ------
    UnreachableReferenceError
        No equilibrium within the input bounds produces the reference.
    """
    plant = AirPath4() if plant is None else plant
    tv = check_theta(theta)
    r = check_reference(reference)
    un = u_nominal(tv) if u_nom is None else check_inputs(u_nom)
    start = steady_state(plant, np.clip(un, INPUT_LOWER, INPUT_UPPER), tv)
    if np.all(np.abs(start.y - r) <= np.array([1e-9 * r[0], 1e-11])):
        # u_nom itself produces r: the objective's global minimum (zero) within the bounds.
        return start
    problem = _FeedforwardProblem(plant, r, tv, un)
    z = problem.solve(problem.pack(start.x, start.u))
    x, u = problem.unpack(z)
    if not _is_steady(plant, x, u, tv) or np.max(np.abs(problem.constraints(z))) > 1e-8:
        raise UnreachableReferenceError(
            f"reference p_im = {r[0] / 1e3:.1f} kPa, F_egr = {r[1]:.3f} is not reachable at "
            f"n_e = {tv[0]:g} rpm, u_delta = {tv[1]:g} mg/cycle with inputs within "
            f"throttle [{INPUT_LOWER[0]:g}, {INPUT_UPPER[0]:g}] %, EGR [{INPUT_LOWER[1]:g}, "
            f"{INPUT_UPPER[1]:g}] %, VGT [{INPUT_LOWER[2]:g}, {INPUT_UPPER[2]:g}] %"
        )
    return SteadyState(x=x, u=u, y=np.array([x[0], x[3]]), theta=tv)


class _FeedforwardProblem:
    """Decision vector z = (p_em/1e5, W_c/0.1, u/10) with p_im, F_egr fixed by r."""

    def __init__(self, plant: AirPath4, r: FloatArray, theta: FloatArray, u_nom: FloatArray):
        self.plant, self.r, self.theta = plant, r, theta
        self.z_nom = u_nom / _U_SCALE
        self.lower = np.concatenate([[0.3, 1e-3], INPUT_LOWER / _U_SCALE])
        self.upper = np.concatenate([[8.0, 30.0], INPUT_UPPER / _U_SCALE])

    def pack(self, x: FloatArray, u: FloatArray) -> FloatArray:
        z = np.concatenate([[x[1] / 1e5, x[2] / 0.1], u / _U_SCALE])
        clipped: FloatArray = np.clip(z, self.lower, self.upper)
        return clipped

    def unpack(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        x = np.array([self.r[0], z[0] * 1e5, z[1] * 0.1, self.r[1]])
        return x, z[2:] * _U_SCALE

    def constraints(self, z: FloatArray) -> FloatArray:
        x, u = self.unpack(z)
        return scaled_rates(self.plant, x, u, self.theta) * 1e3

    def solve(self, z0: FloatArray) -> FloatArray:
        def cost(z: FloatArray) -> float:
            return float(np.sum((z[2:] - self.z_nom) ** 2))

        def grad(z: FloatArray) -> FloatArray:
            g = np.zeros_like(z)
            g[2:] = 2.0 * (z[2:] - self.z_nom)
            return g

        sol = optimize.minimize(
            cost,
            z0,
            jac=grad,
            method="SLSQP",
            bounds=list(zip(self.lower, self.upper, strict=True)),
            constraints=[{"type": "eq", "fun": self.constraints, "jac": self._jacobian}],
            options={"ftol": 1e-11, "maxiter": 200},
        )
        return self._polish(np.clip(sol.x, self.lower, self.upper))

    def _polish(self, z: FloatArray) -> FloatArray:
        """Gauss–Newton on the equality constraints, inputs on a bound held there."""
        free = np.ones(z.size, dtype=bool)
        free[2:] = (z[2:] > self.lower[2:] + 1e-9) & (z[2:] < self.upper[2:] - 1e-9)
        for _ in range(8):
            g = self.constraints(z)
            if np.max(np.abs(g)) < 1e-12:
                break
            jac = self._jacobian(z)[:, free]
            step = np.linalg.lstsq(jac, -g, rcond=None)[0]
            z = z.copy()
            z[free] += step
            z = np.clip(z, self.lower, self.upper)
        return z

    def _jacobian(self, z: FloatArray) -> FloatArray:
        jac = np.empty((4, z.size))
        for j in range(z.size):
            h = 1e-6 * max(1.0, abs(z[j]))
            zp, zm = z.copy(), z.copy()
            zp[j] += h
            zm[j] -= h
            jac[:, j] = (self.constraints(zp) - self.constraints(zm)) / (2 * h)
        return jac
