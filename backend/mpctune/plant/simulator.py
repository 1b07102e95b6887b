"""Stateful plant simulators sharing one step interface (do-mpc style).

Both plants offer ``simulator(u0, theta0)``: a :class:`PlantSimulator` started at that
plant's steady state for ``u0`` at ``theta0``.  ``make_step(u, theta, dt)`` advances it by one
zero-order-hold interval and returns the state as the MPC sees it.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from mpctune.errors import InvalidInputError
from mpctune.plant.airpath4_kernels import PackedPlant, step_kernel
from mpctune.plant.envelope import check_point
from mpctune.plant.parameters import FloatArray


@runtime_checkable
class PlantSimulator(Protocol):
    """A plant being simulated: ``make_step`` advances it, the properties read it.

    Attributes
    ----------
    mpc_state : ndarray, shape (4,)
        (p_im [Pa], p_em [Pa], W_c [kg/s], F_egr [-]) as the MPC sees it.
    outputs : ndarray, shape (2,)
        (p_im [Pa], F_egr [-]).
    time : float
        Simulated time [s] since the start.
    """

    @property
    def mpc_state(self) -> FloatArray: ...

    @property
    def outputs(self) -> FloatArray: ...

    @property
    def time(self) -> float: ...

    def make_step(self, u: object, theta: object, dt: float) -> FloatArray:
        """Hold ``u`` [% open] and ``theta`` for ``dt`` [s]; returns the new mpc_state."""
        ...


def check_dt(dt: float) -> float:
    """``dt`` as a positive finite float [s]."""
    if not (math.isfinite(dt) and dt > 0.0):
        raise InvalidInputError(f"time step dt must be positive and finite [s], got {dt}")
    return float(dt)


class AirPath4Simulator:
    """:class:`~mpctune.plant.airpath4.AirPath4` as a stateful simulator.

    Parameters
    ----------
    plant : AirPath4 (or any plant of the AirPath4 kernels' packed parameters)
    x0 : ndarray, shape (4,)
        Initial state.
    """

    def __init__(self, plant: PackedPlant, x0: FloatArray) -> None:
        self.plant = plant
        self._x = np.array(x0, dtype=np.float64)
        self._t = 0.0
        self._omega_ws = np.zeros(1)

    @property
    def mpc_state(self) -> FloatArray:
        return self._x.copy()

    @property
    def outputs(self) -> FloatArray:
        return np.array([self._x[0], self._x[3]])

    @property
    def time(self) -> float:
        return self._t

    def make_step(self, u: object, theta: object, dt: float) -> FloatArray:
        """Advance by ``dt`` [s] (RK4, sub-steps ≤ 10 ms) with u, θ held; returns x (4,)."""
        _, uv, tv = check_point(self._x, u, theta)
        x_next: FloatArray = step_kernel(
            self._x, uv, tv, check_dt(dt), self.plant.vector, self._omega_ws
        )
        if not np.all(np.isfinite(x_next)):
            raise InvalidInputError(f"AirPath4 diverged at t = {self._t:g} s with u = {uv}")
        self._x = x_next
        self._t += dt
        return self._x.copy()
