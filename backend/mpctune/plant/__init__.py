"""The nonlinear diesel air-path plant: models, steady states, linear models, regions, cycles.

Public API (see ``docs/interfaces.md``): :func:`load_parameters`, :class:`AirPath4`,
:class:`WahlstromEriksson`,
:func:`steady_state`, :func:`feedforward`, :func:`linearise` / :class:`LinearModel`,
:class:`Region`, :class:`RegionSet`, :func:`default_regions`, :class:`ReferenceMap`,
:data:`INPUT_LOWER`, :data:`INPUT_UPPER`, :func:`u_nominal`, :class:`FeedforwardMap` /
:func:`feedforward_map`, :func:`eudc_profile`, :class:`PlantSimulator`.
"""

import mpctune._numba_cache  # noqa: F401  (before any kernel is decorated: keys their caches)
from mpctune.plant.airpath4 import AirPath4, rhs_kernel, step_kernel
from mpctune.plant.cycle import DriveProfile, Truck, eudc_profile
from mpctune.plant.envelope import (
    FUEL_RANGE,
    INPUT_LOWER,
    INPUT_UPPER,
    SPEED_RANGE,
)
from mpctune.plant.ffmap import (
    FeedforwardMap,
    FeedforwardTables,
    feedforward_map,
    interpolate_kernel,
)
from mpctune.plant.ffsolve import check_reference, feedforward
from mpctune.plant.linear import LinearModel, linearise
from mpctune.plant.nominal import u_nominal
from mpctune.plant.parameters import Parameters, load_parameters, params_vector
from mpctune.plant.references import (
    REGION_FUELS,
    REGION_SPEEDS,
    ReferenceMap,
    default_reference_map,
    nominal_reference_map,
)
from mpctune.plant.regions import (
    SAMPLE_TIME,
    Region,
    RegionSet,
    build_regions,
    default_regions,
)
from mpctune.plant.simulator import AirPath4Simulator, PlantSimulator
from mpctune.plant.steady import SteadyState, steady_state
from mpctune.plant.wahlstrom import WahlstromEriksson, WahlstromErikssonSimulator

__all__ = [
    "FUEL_RANGE",
    "INPUT_LOWER",
    "INPUT_UPPER",
    "REGION_FUELS",
    "REGION_SPEEDS",
    "SAMPLE_TIME",
    "SPEED_RANGE",
    "AirPath4",
    "AirPath4Simulator",
    "DriveProfile",
    "FeedforwardMap",
    "FeedforwardTables",
    "LinearModel",
    "Parameters",
    "PlantSimulator",
    "ReferenceMap",
    "Region",
    "RegionSet",
    "SteadyState",
    "Truck",
    "WahlstromEriksson",
    "WahlstromErikssonSimulator",
    "build_regions",
    "check_reference",
    "default_reference_map",
    "default_regions",
    "eudc_profile",
    "feedforward",
    "feedforward_map",
    "interpolate_kernel",
    "linearise",
    "load_parameters",
    "nominal_reference_map",
    "params_vector",
    "rhs_kernel",
    "steady_state",
    "step_kernel",
    "u_nominal",
]
