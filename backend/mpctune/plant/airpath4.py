"""`AirPath4`: the paper's four-state air-path model.

States x = (p_im [Pa], p_em [Pa], W_c [kg/s], F_egr [-]), inputs u = (u_thr, u_egr, u_vgt)
[% open], operating point θ = (n_e [rpm], u_δ [mg/cycle/cylinder]), outputs
y = (p_im, F_egr).  The compressor flow relaxes with τ_tc toward W_c*, the flow at the
turbo speed balancing turbine and compressor power (:mod:`mpctune.plant.turbo`).

The compiled kernels (:func:`rhs_kernel`, :func:`step_kernel`, :func:`rhs_batch_kernel`,
:func:`simulate_kernel`) live in :mod:`mpctune.plant.airpath4_kernels` and are re-exported
here (``mpctune.plant.airpath4.step_kernel`` is the documented name); :class:`AirPath4`
wraps them with argument checks.
"""

from __future__ import annotations

import math

import numpy as np

from mpctune.errors import InvalidInputError
from mpctune.plant.airpath4_kernels import (
    rhs_batch_kernel,
    rhs_kernel,
    simulate_kernel,
    step_kernel,
)
from mpctune.plant.envelope import (
    check_batch,
    check_inputs_batch,
    check_point,
    check_state,
    check_theta_batch,
)
from mpctune.plant.parameters import (
    FloatArray,
    Parameters,
    load_parameters,
    params_vector,
)
from mpctune.plant.simulator import AirPath4Simulator
from mpctune.plant.steady import steady_state

__all__ = [
    "AirPath4",
    "params_vector",
    "rhs_batch_kernel",
    "rhs_kernel",
    "simulate_kernel",
    "step_kernel",
]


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
        return AirPath4Simulator(self, steady_state(self, u0, theta0).x)

    def simulate(self, x0: object, u: object, theta: object, dt: float, n_steps: int) -> FloatArray:
        """Trajectory at constant u, θ: states at k·dt, k = 0..n_steps, shape (n_steps+1, 4)."""
        xv, uv, tv = check_point(x0, u, theta)
        traj: FloatArray = simulate_kernel(xv, uv, tv, float(dt), int(n_steps), self.vector)
        return traj
