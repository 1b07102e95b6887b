"""Steady-state feedforward (x_r*, u_r*) for a reference r at an operating point θ.

Solves 0 = f(x, u, θ), r = h(x, u, θ) within the input bounds; three inputs and two outputs
leave one degree of freedom, resolved by minimising ‖(u − u_nom(θ))/10 %‖² (plant spec).
The fast formulation works on (p_em, W_c, u) with p_im and F_egr fixed by r (SLSQP on the
state equations, its exit status checked: a failed run is restarted from the feasible point
it was projected to).  Where its linearisation misleads it — near ambient boost, where the
compressor map is steep, or with a closed EGR path — a slower input-space formulation takes
over: the same objective over u alone, subject to the steady-state outputs y_ss(u) = r.
Whatever the local solver returned, the result is then moved to the constrained minimum
along the one-dimensional solution curve (:func:`mpctune.plant.ffcurve.curve_minimum`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import optimize

from mpctune.errors import ConvergenceError, InvalidInputError, UnreachableReferenceError
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.airpath4_kernels import simulate_kernel
from mpctune.plant.envelope import INPUT_LOWER, INPUT_UPPER, as_vector, check_inputs, check_theta
from mpctune.plant.ffcurve import curve_minimum
from mpctune.plant.nominal import u_nominal
from mpctune.plant.parameters import FloatArray
from mpctune.plant.steady import (
    SteadyState,
    is_steady,
    polish_steady_state,
    scaled_rates,
    steady_state,
)

_U_SCALE = 10.0  # % : the spec's input scaling for the feedforward objective
_Y_SCALE = np.array([1e4, 0.01])  # Pa, - : output scaling of the input-space constraints
# Input offsets [%] (throttle, EGR, VGT) of the restarts when u_nom's equilibrium fails.
_RESTART_OFFSETS = (
    np.array([0.0, 0.0, -15.0]),
    np.array([0.0, 20.0, -15.0]),
    np.array([-30.0, 0.0, 0.0]),
)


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
    ‖(u − u_nom)/10 %‖² over the remaining degree of freedom (SLSQP; the input-space
    formulation as fallback), then polishes the equations with minimum-norm Gauss–Newton
    steps on the inputs off their bounds.  With ``u_nom`` itself producing r, returns it.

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
    z = _solve_from(problem, start)
    for offset in _RESTART_OFFSETS:
        if problem.acceptable(z):
            break
        # u_nom's equilibrium can be degenerate (no EGR flow when p_im ≥ p_em makes
        # F_egr flat in the inputs): restart from a nearby equilibrium with flow.
        u_start = np.clip(un + offset, INPUT_LOWER, INPUT_UPPER)
        try:
            z = _solve_from(problem, steady_state(plant, u_start, tv, x_guess=start.x))
        except ConvergenceError:
            continue  # no equilibrium to start from there: try the next restart
    if not problem.acceptable(z):
        raise UnreachableReferenceError(
            f"reference p_im = {r[0] / 1e3:.1f} kPa, F_egr = {r[1]:.3f} is not reachable at "
            f"n_e = {tv[0]:g} rpm, u_delta = {tv[1]:g} mg/cycle with inputs within "
            f"throttle [{INPUT_LOWER[0]:g}, {INPUT_UPPER[0]:g}] %, EGR [{INPUT_LOWER[1]:g}, "
            f"{INPUT_UPPER[1]:g}] %, VGT [{INPUT_LOWER[2]:g}, {INPUT_UPPER[2]:g}] %"
        )
    # SLSQP may stop early (or the fallback only find a feasible point): the first-order
    # conditions along the solution curve decide the minimum, not the local solver.
    try:
        z = curve_minimum(problem, z)
    except ConvergenceError:
        if problem.last_status != 0:
            raise  # neither SLSQP nor the curve search certifies a minimum: say so
        # A solution set wider than a curve (degenerate equations): SLSQP's converged
        # KKT point stands.
    x, u = problem.unpack(z)
    return SteadyState(x=x, u=u, y=np.array([x[0], x[3]]), theta=tv)


def _solve_from(problem: _FeedforwardProblem, start: SteadyState) -> FloatArray:
    """State formulation from ``start``, then the input-space fallback if it fails."""
    z = problem.solve(problem.pack(start.x, start.u))
    if not problem.acceptable(z):
        u_alt = _InputSpaceProblem(problem.plant, problem.r, problem.theta, problem.u_nom, start.x)
        u_found = u_alt.solve(start.u)
        if u_found is not None:
            x_alt = u_alt.x_last  # the equilibrium of the last evaluated inputs
            if not np.allclose(u_alt.last_u, u_found):
                x_alt = steady_state(problem.plant, u_found, problem.theta, x_guess=start.x).x
            z = problem.polish(problem.pack(x_alt, u_found))
    return z


class _FeedforwardProblem:
    """Decision vector z = (p_em/1e5, W_c/0.1, u/10) with p_im, F_egr fixed by r."""

    def __init__(self, plant: AirPath4, r: FloatArray, theta: FloatArray, u_nom: FloatArray):
        self.plant, self.r, self.theta, self.u_nom = plant, r, theta, u_nom
        self.z_nom = u_nom / _U_SCALE
        self.lower = np.concatenate([[0.3, 1e-3], INPUT_LOWER / _U_SCALE])
        self.upper = np.concatenate([[8.0, 30.0], INPUT_UPPER / _U_SCALE])
        self.last_status = -1  # exit status of the latest SLSQP run (0: converged)

    def pack(self, x: FloatArray, u: FloatArray) -> FloatArray:
        z = np.concatenate([[x[1] / 1e5, x[2] / 0.1], u / _U_SCALE])
        clipped: FloatArray = np.clip(z, self.lower, self.upper)
        return clipped

    def unpack(self, z: FloatArray) -> tuple[FloatArray, FloatArray]:
        x = np.array([self.r[0], z[0] * 1e5, z[1] * 0.1, self.r[1]])
        return x, z[2:] * _U_SCALE

    def acceptable(self, z: FloatArray) -> bool:
        """z is an equilibrium producing r (scaled residuals below 1e-8)."""
        x, u = self.unpack(z)
        return is_steady(self.plant, x, u, self.theta) and bool(
            np.max(np.abs(self.constraints(z))) <= 1e-8
        )

    def constraints(self, z: FloatArray) -> FloatArray:
        x, u = self.unpack(z)
        return scaled_rates(self.plant, x, u, self.theta) * 1e3

    def solve(self, z0: FloatArray) -> FloatArray:
        """SLSQP from ``z0``, polished; restarted once from its feasible projection when
        it exits with a failure status (typically "singular matrix C" from an infeasible
        start), so a failed run is never taken for the minimum."""
        z = self._slsqp(z0)
        if self.last_status != 0 and self.acceptable(z):
            z_again = self._slsqp(z)
            if self.acceptable(z_again):
                z = z_again
        return z

    def _slsqp(self, z0: FloatArray) -> FloatArray:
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
            constraints=[{"type": "eq", "fun": self.constraints, "jac": self.jacobian}],
            options={"ftol": 1e-11, "maxiter": 200},
        )
        self.last_status = int(sol.status)
        return self.polish(np.clip(sol.x, self.lower, self.upper))

    def polish(self, z: FloatArray) -> FloatArray:
        """Gauss–Newton on the equality constraints, inputs on a bound held there."""
        free = np.ones(z.size, dtype=bool)
        free[2:] = (z[2:] > self.lower[2:] + 1e-9) & (z[2:] < self.upper[2:] - 1e-9)
        for _ in range(8):
            g = self.constraints(z)
            if np.max(np.abs(g)) < 1e-12:
                break
            jac = self.jacobian(z)[:, free]
            step = np.linalg.lstsq(jac, -g, rcond=None)[0]
            z = z.copy()
            z[free] += step
            z = np.clip(z, self.lower, self.upper)
        return z

    def jacobian(self, z: FloatArray) -> FloatArray:
        """Central-difference Jacobian of :meth:`constraints`, shape (4, 5)."""
        return _central_jacobian(self.constraints, z, 1e-6, rows=4)


class _InputSpaceProblem:
    """min ‖(u − u_nom)/10‖² over u in the bounds subject to y_ss(u) = r (SLSQP).

    Each evaluation is a steady state, warm-started from the previous one (Newton), so the
    model's stiff spots cannot mislead a linearisation in the states.
    """

    def __init__(
        self,
        plant: AirPath4,
        r: FloatArray,
        theta: FloatArray,
        u_nom: FloatArray,
        x_start: FloatArray,
    ):
        self.plant, self.r, self.theta = plant, r, theta
        self.z_nom = u_nom / _U_SCALE
        self.x_last = x_start.copy()
        self.last_u = np.full(3, np.nan)
        self._cache: dict[tuple[float, ...], FloatArray] = {}

    def outputs(self, z: FloatArray) -> FloatArray:
        """Scaled output error (y_ss(u) − r)/(10 kPa, 0.01) at u = 10·z, shape (2,)."""
        key = tuple(float(v) for v in z)
        if key not in self._cache:
            u = np.clip(z * _U_SCALE, INPUT_LOWER, INPUT_UPPER)
            x = polish_steady_state(self.plant, self.x_last, u, self.theta)
            if not (np.all(np.isfinite(x)) and is_steady(self.plant, x, u, self.theta)):
                x = self._settle(u)
            self.x_last, self.last_u = x, u
            self._cache[key] = (np.array([x[0], x[3]]) - self.r) / _Y_SCALE
        return self._cache[key]

    def _settle(self, u: FloatArray) -> FloatArray:
        """Steady state at u; where there is none (e.g. the compressor chattering at
        ambient pressure with a nearly closed throttle) the state after 4 s, so that the
        line search sees a finite, large error and backs off."""
        try:
            return steady_state(self.plant, u, self.theta, x_guess=self.x_last).x
        except ConvergenceError:
            end: FloatArray = simulate_kernel(
                self.x_last, u, self.theta, 0.01, 400, self.plant.vector
            )[-1]
            return end

    def jacobian(self, z: FloatArray) -> FloatArray:
        """Central differences of :meth:`outputs`, shape (2, 3)."""
        return _central_jacobian(self.outputs, z, 1e-4, rows=2)

    def solve(self, u0: FloatArray) -> FloatArray | None:
        """Inputs [%] producing r to 1e-3 (10 Pa, 1e-5), or None when SLSQP finds none."""
        z0 = np.clip(u0, INPUT_LOWER, INPUT_UPPER) / _U_SCALE
        sol = optimize.minimize(
            lambda z: float(np.sum((z - self.z_nom) ** 2)),
            z0,
            jac=lambda z: 2.0 * (z - self.z_nom),
            method="SLSQP",
            bounds=list(zip(INPUT_LOWER / _U_SCALE, INPUT_UPPER / _U_SCALE, strict=True)),
            constraints=[{"type": "eq", "fun": self.outputs, "jac": self.jacobian}],
            options={"ftol": 1e-10, "maxiter": 100},
        )
        z = np.clip(sol.x, INPUT_LOWER / _U_SCALE, INPUT_UPPER / _U_SCALE)
        # A start for the exact polish in the state formulation, which enforces 1e-8.
        if np.max(np.abs(self.outputs(z))) > 1e-3:
            return None
        u: FloatArray = z * _U_SCALE
        return u


def _central_jacobian(
    fun: Callable[[FloatArray], FloatArray], z: FloatArray, step: float, *, rows: int
) -> FloatArray:
    """Central-difference Jacobian of ``fun`` at ``z``; relative step ``step``, (rows, n)."""
    jac = np.empty((rows, z.size))
    for j in range(z.size):
        h = step * max(1.0, abs(z[j]))
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        jac[:, j] = (fun(zp) - fun(zm)) / (2 * h)
    return jac
