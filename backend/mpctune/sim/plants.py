"""The plant a closed loop runs on: a :class:`~mpctune.plant.PlantSpec` as a compiled plant
(:class:`CompiledPlant`) or as a stateful Python simulator.

Starting points: AirPath4 starts at the scenario's start state, the higher-fidelity plant
at its own steady state for the start inputs.  AirPath4 variants (actuator dynamics,
scaled parameters) are not simulated yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.plant.actuators import actuator_constants, we_mpc_state
from mpctune.plant.airpath4 import AirPath4
from mpctune.plant.parameters import TAU_DEGR, TAU_DVGT, params_vector
from mpctune.plant.plantset import PlantSpec, plant_spec
from mpctune.plant.steady import steady_state
from mpctune.plant.wahlstrom import MAX_SUBSTEP as WE_MAX_SUBSTEP
from mpctune.plant.wahlstrom import WahlstromEriksson, WahlstromErikssonSimulator
from mpctune.sim.scenario import AirPath4Stepper, PlantSimulator, StartPoint, airpath4_params

FloatArray = NDArray[np.float64]

#: Plant kinds of the compiled loop (:class:`CompiledPlant`).
PLANT_AIRPATH4 = 0
PLANT_WAHLSTROM = 2


@dataclass(frozen=True)
class CompiledPlant:
    """The plant of a compiled run, as the kernel takes it.

    Attributes
    ----------
    kind : int
        PLANT_AIRPATH4 or PLANT_WAHLSTROM.
    params : ndarray
        Packed parameters (:func:`mpctune.plant.parameters.params_vector`).
    z0 : ndarray, shape (nz,)
        Initial plant state: AirPath4 (4,), higher-fidelity plant (8,).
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


def _check_supported(spec: PlantSpec) -> None:
    if spec.base == "airpath4" and not spec.nominal:
        raise InvalidInputError(
            f"plant {spec.name!r}: AirPath4 variants (actuator dynamics, scaled parameters) "
            "are not simulated yet"
        )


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


def start_state(spec: PlantSpec, start: StartPoint, theta0: FloatArray) -> FloatArray:
    """The plant's initial state: AirPath4 and variants (4,) (without actuator states),
    the higher-fidelity plant (8,)."""
    if spec.base == "airpath4" and not spec.scale:
        return np.array(start.x, dtype=np.float64)
    return np.array(_steady_start(spec, *_key(start, theta0)))


def compiled_plant(
    spec: PlantSpec, start: StartPoint, theta0: FloatArray, dt: float
) -> CompiledPlant:
    """``spec`` as the compiled loop's plant, at its starting point, for sample time ``dt``."""
    _check_supported(spec)
    p = plant_params(spec)
    u0 = np.array(start.u, dtype=np.float64)
    z0 = start_state(spec, start, theta0)
    if is_design_model(spec):
        return CompiledPlant(PLANT_AIRPATH4, p, z0, z0.copy(), u0, np.zeros(5))
    if spec.base == "wahlstrom":
        n_sub = max(1, math.ceil(dt / WE_MAX_SUBSTEP - 1e-9))  # as the Python simulator
        const = actuator_constants(dt, n_sub, float(p[TAU_DEGR]), float(p[TAU_DVGT]))
        x0 = np.empty(4)
        we_mpc_state(z0, float(u0[0]), np.asarray(theta0, dtype=np.float64), p, x0)
        return CompiledPlant(PLANT_WAHLSTROM, p, z0, x0, u0, const)
    raise InvalidInputError(f"plant {spec.name!r}: no compiled kernel")


def simulator_for(spec: PlantSpec, start: StartPoint, theta0: FloatArray) -> PlantSimulator:
    """A stateful Python simulator of ``spec`` at its starting point (the reference path).

    The higher-fidelity plant is :class:`~mpctune.plant.WahlstromErikssonSimulator` (its
    delays kept as a timed command history), independent of the compiled kernels' delay
    line.
    """
    _check_supported(spec)
    z0 = start_state(spec, start, theta0)
    if is_design_model(spec):
        return AirPath4Stepper(z0, airpath4_params())
    if spec.base == "wahlstrom":
        plant = WahlstromEriksson(spec.parameters())
        return WahlstromErikssonSimulator(
            plant, z0, np.array(start.u, dtype=np.float64), np.array(theta0, dtype=np.float64)
        )
    raise InvalidInputError(f"plant {spec.name!r}: no simulator")
