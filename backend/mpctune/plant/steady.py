"""Steady states of AirPath4 for given inputs.

:func:`steady_state` settles the plant by simulation (which finds the stable equilibrium
the real engine would reach) and polishes the result with a Newton-type root solve.  The
feedforward for a given reference is in :mod:`mpctune.plant.ffsolve`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import optimize

from mpctune.errors import ConvergenceError
from mpctune.plant.airpath4_kernels import PackedPlant, rhs_kernel, simulate_kernel
from mpctune.plant.envelope import as_vector, check_inputs, check_theta
from mpctune.plant.parameters import (
    P_AMB,
    R_A,
    T_IM,
    TAU_TC,
    V_IM,
    FloatArray,
    load_parameters,
    params_vector,
)

_STATE_SCALE = np.array([1e5, 1e5, 0.1, 0.1])  # Pa, Pa, kg/s, - : typical magnitudes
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


@dataclass(frozen=True)
class _PackedDefault:
    vector: FloatArray


@lru_cache(maxsize=1)
def _design_plant() -> PackedPlant:
    """The packaged parameters as a :class:`PackedPlant` (what ``AirPath4()`` carries)."""
    return _PackedDefault(params_vector(load_parameters()))


def residual_scale(p: FloatArray) -> FloatArray:
    """Divisors turning ẋ into comparable kg/s-equivalent residuals, shape (4,)."""
    k_im = p[R_A] * p[T_IM] / p[V_IM]
    return np.array([k_im, k_im, 1.0 / p[TAU_TC], k_im / p[P_AMB]])


def scaled_rates(
    plant: PackedPlant, x: FloatArray, u: FloatArray, theta: FloatArray, guess: float = 0.0
) -> FloatArray:
    """ẋ divided by :func:`residual_scale` (no argument checks: internal solves), (4,)."""
    out = np.empty(4)
    rhs_kernel(x, u, theta, plant.vector, guess, out)
    scaled: FloatArray = out / residual_scale(plant.vector)
    return scaled


def polish_steady_state(
    plant: PackedPlant, x0: FloatArray, u: FloatArray, theta: FloatArray
) -> FloatArray:
    """Newton-type (MINPACK hybrid) solve of ẋ = 0 from ``x0``; may fail (check it)."""

    def fun(z: FloatArray) -> FloatArray:
        return scaled_rates(plant, z * _STATE_SCALE, u, theta)

    sol = optimize.root(fun, x0 / _STATE_SCALE, method="hybr", options={"xtol": 1e-13})
    x: FloatArray = sol.x * _STATE_SCALE
    return x


def steady_state(
    plant: PackedPlant | None, u: object, theta: object, *, x_guess: object | None = None
) -> SteadyState:
    """Equilibrium of ``plant`` (default AirPath4) at constant inputs ``u`` and ``theta``.

    Parameters
    ----------
    plant : AirPath4 or None
        The plant (any with AirPath4's packed parameter vector); None for the design model.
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
    plant = _design_plant() if plant is None else plant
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
        x = polish_steady_state(plant, x_sim, uv, tv)
        if np.all(np.isfinite(x)) and is_steady(plant, x, uv, tv):
            return SteadyState(x=x, u=uv, y=np.array([x[0], x[3]]), theta=tv)
        x0 = x_sim
    raise ConvergenceError(f"no steady state found for u={uv.tolist()} at theta={tv.tolist()}")


def is_steady(plant: PackedPlant, x: FloatArray, u: FloatArray, theta: FloatArray) -> bool:
    return bool(x[0] > 0 and x[1] > 0 and np.max(np.abs(scaled_rates(plant, x, u, theta))) < 1e-9)
