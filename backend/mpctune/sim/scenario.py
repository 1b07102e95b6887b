"""The spec's step-response scenario of a region, and the plants it runs on.

Start at the steady state for the reference r(θ♯) + (+10 kPa, −0.03) at θ♯, step the
reference to r(θ♯) at t = 0 and simulate 5 s = 250 samples of Ts = 20 ms.  Outputs are
normalised as (y − y(0)) / (r − y(0)), so a perfect response goes 0 → 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache, lru_cache
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from mpctune.mpc.controller import RegionLike
from mpctune.plant import feedforward
from mpctune.plant.airpath4_kernels import step_kernel
from mpctune.plant.parameters import params_vector

FloatArray = NDArray[np.float64]

#: MPC / simulation sample time [s].
TS = 0.02
#: Samples of the step response after t = 0 (5 s).
N_STEPS = 250
#: Start-reference offset (Δp_im [Pa], ΔF_egr [-]) from the region's reference.
START_OFFSET = np.array([10.0e3, -0.03])
START_OFFSET.setflags(write=False)


class RegionRef(RegionLike, Protocol):
    """What the scenario needs of a :class:`mpctune.plant.Region`."""

    @property
    def theta(self) -> FloatArray: ...

    @property
    def reference(self) -> FloatArray: ...


@dataclass(frozen=True)
class StartPoint:
    """Initial condition of a step response: AirPath4 state (4,), inputs [%] (3,), y (2,)."""

    x: FloatArray
    u: FloatArray
    y: FloatArray


@lru_cache(maxsize=256)
def _start_point_cached(theta: tuple[float, float], start_ref: tuple[float, float]) -> StartPoint:
    ss = feedforward(np.array(start_ref), np.array(theta))
    x, u, y = (np.array(a, dtype=np.float64) for a in (ss.x, ss.u, ss.y))
    for a in (x, u, y):
        a.setflags(write=False)
    return StartPoint(x=x, u=u, y=y)


def start_point(region: RegionRef) -> StartPoint:
    """AirPath4 steady state for r(θ♯) + START_OFFSET at θ♯ (cached per region data)."""
    theta = np.asarray(region.theta, dtype=np.float64)
    start_ref = np.asarray(region.reference, dtype=np.float64) + START_OFFSET
    return _start_point_cached(
        (float(theta[0]), float(theta[1])), (float(start_ref[0]), float(start_ref[1]))
    )


class AirPath4Stepper:
    """AirPath4 advanced by its compiled ``step_kernel`` from a given state.

    The same plant code as the compiled closed loop, so the Python loop over it reproduces
    that loop exactly.

    Parameters
    ----------
    x0 : ndarray, shape (4,)
        Initial state (physical units).
    params : ndarray
        Packed parameters (:func:`mpctune.plant.parameters.params_vector`).
    """

    def __init__(self, x0: FloatArray, params: FloatArray) -> None:
        self._x = np.array(x0, dtype=np.float64)
        self._p = params
        self._omega = np.zeros(1)
        self.time = 0.0

    def make_step(self, u: object, theta: object, dt: float) -> FloatArray:
        """Hold ``u`` [%] at ``theta`` for ``dt`` [s]; returns the new state."""
        self._x = step_kernel(
            self._x, np.asarray(u, dtype=np.float64), np.asarray(theta, dtype=np.float64),
            dt, self._p, self._omega,
        )  # fmt: skip
        self.time += dt
        return self._x.copy()

    @property
    def mpc_state(self) -> FloatArray:
        """The state (4,)."""
        return self._x.copy()

    @property
    def outputs(self) -> FloatArray:
        """(p_im [Pa], F_egr [-])."""
        return self._x[[0, 3]].copy()


@cache
def airpath4_params() -> FloatArray:
    """Packed parameters of the default AirPath4 (read-only)."""
    p = np.array(params_vector(), dtype=np.float64)
    p.setflags(write=False)
    return p


def normalise(y: FloatArray, reference: FloatArray) -> FloatArray:
    """(y − y(0)) / (r − y(0)) per output; ``y`` (n, 2), ``reference`` (2,) or (n, 2)."""
    y0 = y[0]
    out: FloatArray = (y - y0) / (np.asarray(reference, dtype=np.float64) - y0)
    return out
