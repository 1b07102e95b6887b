"""The plant a closed loop runs on: a :class:`~mpctune.plant.PlantSpec` as a compiled plant
(:class:`CompiledPlant`) or as a stateful Python simulator.

Starting points (:func:`plant_start`): every plant starts at rest *at the scenario's start
outputs* (the start reference), with the inputs it needs for them — so a response is the
same step on every plant and its normalisation means the same.  AirPath4 and the variants
that scale no parameter start at the scenario's start state; the higher-fidelity plant at
its own steady state for the start inputs (its equilibria are AirPath4's, so the outputs
are the start reference); a variant with scaled parameters at its own feedforward for the
start reference (other inputs than the design model's: the mismatch the controller must
cope with).  Actuator states start at the start inputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError, MpctuneError
from mpctune.plant.actuators import (
    actuator_constants,
    actuator_substeps,
    variant_advance,
    we_mpc_state,
)
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.ffsolve import feedforward
from mpctune.plant.parameters import MAX_SUBSTEP, TAU_DEGR, TAU_DVGT, params_vector
from mpctune.plant.plantset import PlantSpec, plant_spec
from mpctune.plant.simulator import PlantSimulator
from mpctune.plant.steady import steady_state
from mpctune.plant.wahlstrom import MAX_SUBSTEP as WE_MAX_SUBSTEP
from mpctune.plant.wahlstrom import WahlstromEriksson, WahlstromErikssonSimulator
from mpctune.sim.scenario import AirPath4Stepper, StartPoint, airpath4_params

FloatArray = NDArray[np.float64]

#: Plant kinds of the compiled loop (:class:`CompiledPlant`).
PLANT_AIRPATH4 = 0
PLANT_VARIANT = 1
PLANT_WAHLSTROM = 2

#: Largest RK4 sub-step of an AirPath4 variant with actuator dynamics [s] (as the
#: higher-fidelity plant's: the 25 ms VGT lag and the delays need the finer grid).
VARIANT_MAX_SUBSTEP = 0.005


@dataclass(frozen=True)
class CompiledPlant:
    """The plant of a compiled run, as the kernel takes it.

    Attributes
    ----------
    kind : int
        PLANT_AIRPATH4, PLANT_VARIANT or PLANT_WAHLSTROM.
    params : ndarray
        Packed parameters (:func:`mpctune.plant.parameters.params_vector`).
    z0 : ndarray, shape (nz,)
        Initial plant state: AirPath4 (4,), variant (6,) = AirPath4 state and EGR/VGT
        positions, higher-fidelity plant (8,).
    x0 : ndarray, shape (4,)
        The MPC's state at the start.
    u0 : ndarray, shape (3,)
        Command held before the start [% open].
    const : ndarray, shape (5,)
        Actuator constants for the run's sample time
        (:func:`mpctune.plant.actuators.actuator_constants`).
    """

    kind: int
    params: FloatArray
    z0: FloatArray
    x0: FloatArray
    u0: FloatArray
    const: FloatArray

    @classmethod
    def airpath4(cls, x_start: FloatArray, params: FloatArray) -> CompiledPlant:
        """AirPath4 from ``x_start`` (4,)."""
        x = np.array(x_start, dtype=np.float64)
        return cls(PLANT_AIRPATH4, params, x, x.copy(), np.zeros(3), np.zeros(5))


def resolve_plant(plant: str | PlantSpec) -> PlantSpec:
    """The :class:`PlantSpec` of a name of :data:`mpctune.plant.NAMED_PLANTS` or a spec."""
    if not isinstance(plant, str | PlantSpec):
        raise InvalidInputError(f"plant must be a name or a PlantSpec, got {type(plant).__name__}")
    return plant_spec(plant)


def is_design_model(spec: PlantSpec) -> bool:
    """Whether ``spec`` is AirPath4 itself (no scaled parameter, no actuator dynamics)."""
    return spec.base == "airpath4" and spec.nominal


def _readonly(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


@lru_cache(maxsize=64)
def plant_params(spec: PlantSpec) -> FloatArray:
    """Packed parameters of ``spec``'s model (read-only, cached per spec)."""
    if not spec.scale:
        return airpath4_params()
    return _readonly(np.array(params_vector(spec.parameters()), dtype=np.float64))


@lru_cache(maxsize=512)
def _steady_start(
    spec: PlantSpec, theta: tuple[float, float], u: tuple[float, float, float]
) -> FloatArray:
    """The plant's own steady state for inputs ``u`` at ``theta`` (AirPath4 (4,) or WE (8,))."""
    if spec.base == "wahlstrom":
        return _readonly(WahlstromEriksson(spec.parameters()).steady_state(u, theta))
    x = steady_state(AirPath4(spec.parameters()), np.array(u), np.array(theta)).x
    return _readonly(np.array(x, dtype=np.float64))


def _key(
    start: StartPoint, theta0: FloatArray
) -> tuple[tuple[float, float], tuple[float, float, float]]:
    th = np.asarray(theta0, dtype=np.float64)
    u = np.asarray(start.u, dtype=np.float64)
    return (float(th[0]), float(th[1])), (float(u[0]), float(u[1]), float(u[2]))


@lru_cache(maxsize=512)
def _variant_start(
    spec: PlantSpec, theta: tuple[float, float], y: tuple[float, float]
) -> tuple[FloatArray, FloatArray]:
    """A scaled variant's own feedforward (x (4,), u (3,)) for the outputs ``y``."""
    try:
        ss = feedforward(np.array(y), np.array(theta), plant=AirPath4(spec.parameters()))
    except MpctuneError as exc:
        raise InvalidInputError(
            f"plant {spec.name!r} cannot start at the outputs {y} at θ = {theta}: {exc}"
        ) from exc
    return _readonly(np.array(ss.x, dtype=np.float64)), _readonly(np.array(ss.u, dtype=np.float64))


def plant_start(
    spec: PlantSpec, start: StartPoint, theta0: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The plant's initial state and the inputs holding it (module docstring).

    Returns
    -------
    z0 : ndarray
        AirPath4 and variants (4,) (without actuator states), the higher-fidelity plant (8,).
    u0 : ndarray, shape (3,)
        The inputs [% open] at rest before the start (the delay lines' past).
    """
    th = np.asarray(theta0, dtype=np.float64)
    if spec.base == "airpath4" and spec.scale:
        y = np.asarray(start.y, dtype=np.float64)
        x, u = _variant_start(spec, (float(th[0]), float(th[1])), (float(y[0]), float(y[1])))
        return np.array(x), np.array(u)
    u0 = np.array(start.u, dtype=np.float64)
    if spec.base == "airpath4":
        return np.array(start.x, dtype=np.float64), u0
    return np.array(_steady_start(spec, *_key(start, th))), u0


def compiled_plant(
    spec: PlantSpec, start: StartPoint, theta0: FloatArray, dt: float
) -> CompiledPlant:
    """``spec`` as the compiled loop's plant, at its starting point, for sample time ``dt``."""
    p = plant_params(spec)
    z0, u0 = plant_start(spec, start, theta0)
    if is_design_model(spec):
        return CompiledPlant(PLANT_AIRPATH4, p, z0, z0.copy(), u0, np.zeros(5))
    if spec.base == "wahlstrom":
        n_sub = max(1, math.ceil(dt / WE_MAX_SUBSTEP - 1e-9))  # as the Python simulator
        const = actuator_constants(dt, n_sub, float(p[TAU_DEGR]), float(p[TAU_DVGT]))
        x0 = np.empty(4)
        we_mpc_state(z0, float(u0[0]), np.asarray(theta0, dtype=np.float64), p, x0)
        return CompiledPlant(PLANT_WAHLSTROM, p, z0, x0, u0, const)
    const = variant_constants(spec, dt, p)
    z = np.concatenate([z0, u0[1:]])
    return CompiledPlant(PLANT_VARIANT, p, z, z0.copy(), u0, const)


def variant_constants(spec: PlantSpec, dt: float, p: FloatArray) -> FloatArray:
    """Actuator constants of an AirPath4 variant: AirPath4's sub-steps without actuator
    dynamics (so a variant with none is AirPath4 exactly), else ≤ VARIANT_MAX_SUBSTEP on a
    grid the delays fall on."""
    max_sub = float(p[MAX_SUBSTEP])
    if spec.has_actuator_dynamics:
        max_sub = min(max_sub, VARIANT_MAX_SUBSTEP)
    delays = tuple(d for d in (spec.egr_delay_s, spec.vgt_delay_s) if d > 0.0)
    n_sub = actuator_substeps(dt, max_sub, delays)
    return actuator_constants(
        dt, n_sub, spec.egr_delay_s, spec.vgt_delay_s, spec.egr_lag_s, spec.vgt_lag_s
    )


class VariantStepper:
    """An AirPath4 variant advanced sample by sample by the compiled loop's own kernel.

    Parameters
    ----------
    spec : PlantSpec
        An AirPath4 variant.
    z0 : ndarray, shape (6,)
        AirPath4 state and the EGR/VGT positions [% open].
    u0 : ndarray, shape (3,)
        Command held before the start.
    """

    def __init__(self, spec: PlantSpec, z0: FloatArray, u0: FloatArray) -> None:
        self.spec = spec
        self._z = np.array(z0, dtype=np.float64)
        self._u0 = np.array(u0, dtype=np.float64)
        self._p = plant_params(spec)
        self._u_hist = np.zeros((64, 3))
        self._k = 0
        self._dt = 0.0
        self._const = np.zeros(5)
        self._omega = np.zeros(1)
        self.time = 0.0

    def make_step(self, u: object, theta: object, dt: float) -> FloatArray:
        """Issue command ``u`` [%] now and hold θ for ``dt`` [s]; returns the MPC state."""
        if self._k == 0:
            self._dt, self._const = float(dt), variant_constants(self.spec, float(dt), self._p)
        elif float(dt) != self._dt:
            raise InvalidInputError("an actuator delay line needs one sample time per run")
        if self._k == self._u_hist.shape[0]:
            self._u_hist = np.concatenate([self._u_hist, np.zeros_like(self._u_hist)])
        self._u_hist[self._k] = np.asarray(u, dtype=np.float64)
        self._z = variant_advance(
            self._z, self._k, self._u_hist, self._u0, np.asarray(theta, dtype=np.float64),
            self._dt, self._p, self._const, self._omega,
        )  # fmt: skip
        self._k += 1
        self.time += dt
        return self.mpc_state

    @property
    def mpc_state(self) -> FloatArray:
        """The AirPath4 state (4,)."""
        return self._z[:4].copy()

    @property
    def outputs(self) -> FloatArray:
        """(p_im [Pa], F_egr [-])."""
        return self._z[[0, 3]].copy()


def simulator_for(spec: PlantSpec, start: StartPoint, theta0: FloatArray) -> PlantSimulator:
    """A stateful Python simulator of ``spec`` at its starting point (the reference path).

    The higher-fidelity plant is :class:`~mpctune.plant.WahlstromErikssonSimulator` (its
    delays kept as a timed command history), independent of the compiled kernels' delay
    line.
    """
    z0, u0 = plant_start(spec, start, theta0)
    if is_design_model(spec):
        return AirPath4Stepper(z0, airpath4_params())
    if spec.base == "wahlstrom":
        plant = WahlstromEriksson(spec.parameters())
        return WahlstromErikssonSimulator(plant, z0, u0, np.array(theta0, dtype=np.float64))
    return VariantStepper(spec, np.concatenate([z0, u0[1:]]), u0)
