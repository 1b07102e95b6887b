"""Run requests of docs/bench-protocol.md: what the service asks a bench to run.

:func:`run_request_controller` writes the ``controller``, ``scenario`` and
``operating_point`` parts of a run request for one region and its weights;
:func:`region_from_request` reads them back into everything a bench needs to build the
MPC (:class:`RunRequest`).  The simulated bench (:mod:`mpctune.refine.benchsim`) runs them.

Examples
--------
>>> from mpctune.plant import default_regions
>>> request = run_request_controller(default_regions()[5], Weights.default())
>>> parsed = region_from_request(request)
>>> parsed.region.index, parsed.horizon, parsed.region.model.Ts
(5, 20, 0.02)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError, WeightsError
from mpctune.mpc import SCALING, RegionController, Scaling, StateBounds, Weights
from mpctune.mpc import spec_state_bounds as _spec_state_bounds
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER
from mpctune.plant import LinearModel, Region
from mpctune.sim.scenario import N_STEPS, TS, start_point

FloatArray = NDArray[np.float64]
JSON = dict[str, Any]

#: Units of the scenario's outputs in a run request (physical, as the MPC works).
REQUEST_OUTPUT_UNITS = {"p_im": "Pa", "egr_rate": "1"}


def _floats(a: FloatArray) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=np.float64)]


def _matrix_json(a: FloatArray) -> list[list[float]]:
    return [_floats(row) for row in np.atleast_2d(np.asarray(a, dtype=np.float64))]


def _bounds_json(a: FloatArray) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(a, dtype=np.float64)]


def run_request_controller(
    region: Region,
    weights: Weights,
    *,
    horizon: int = 20,
    state_bounds: StateBounds | None = None,
    precondition_s: float = 0.0,
) -> JSON:
    """The region-specific parts of a run request (docs/bench-protocol.md).

    Parameters
    ----------
    region : Region
        Supplies θ (the operating point), the reference, the feedforward point
        (x_ss, u_ss) and the discrete deviation model at Ts = 0.02 s.
    weights : Weights
        P, Q, R in the MPC's scaled coordinates.
    horizon : int
    state_bounds : StateBounds, optional
        The MPC's soft state bounds; default the spec's
        (:func:`mpctune.mpc.spec_state_bounds`).
    precondition_s : float
        How long the bench lets the MPC hold the start point before the step [s] (0: the
        spec's open-loop start).

    Returns
    -------
    dict
        ``{"region", "operating_point", "controller", "scenario"}`` of plain lists, floats
        and ``None`` (JSON-serialisable); the scenario is the spec's step from
        r(θ) + START_OFFSET to r(θ) over 5 s, starting from its AirPath4 feedforward inputs.
    """
    bounds = state_bounds if state_bounds is not None else _spec_state_bounds()
    model = region.model
    start = start_point(region)
    theta = _floats(region.theta)
    controller: JSON = {
        "sample_time_s": float(model.Ts if model.Ts is not None else TS),
        "horizon": int(horizon),
        **weights.to_dict(),
        "scaling": {"state": _floats(SCALING.state), "input": _floats(SCALING.input)},
        "model": {k: _matrix_json(getattr(model, k)) for k in ("A", "B", "C", "D")},
        "x_ss": _floats(region.x_ss),
        "u_ss": _floats(region.u_ss),
        "input_bounds": {"lower": _floats(INPUT_LOWER), "upper": _floats(INPUT_UPPER)},
        "state_bounds": {"lower": _bounds_json(bounds.lower), "upper": _bounds_json(bounds.upper)},
    }
    scenario: JSON = {
        "kind": "step",
        "duration_s": float(N_STEPS * TS),
        "start_reference": _floats(start.y),
        "reference": _floats(region.reference),
        "start_inputs": _floats(start.u),
        "precondition_s": float(precondition_s),
        "outputs": dict(REQUEST_OUTPUT_UNITS),
    }
    return {
        "region": int(region.index),
        "operating_point": {"engine_speed_rpm": theta[0], "fuel_mg_per_cycle": theta[1]},
        "controller": controller,
        "scenario": scenario,
    }


@dataclass(frozen=True)
class RequestRegion:
    """A region as a run request gives it (a :class:`~mpctune.mpc.RegionLike`).

    Attributes
    ----------
    index : int
    theta : ndarray, shape (2,)
        (n_e [rpm], u_δ [mg/cycle]).
    reference : ndarray, shape (2,)
        (p_im [Pa], F_egr [-]) after the step.
    x_ss : ndarray, shape (4,)
    u_ss : ndarray, shape (3,)
        (u_thr, u_egr, u_vgt) [% open].
    model : LinearModel
        The discrete deviation model (``Ts`` = the request's sample time).
    """

    index: int
    theta: FloatArray
    reference: FloatArray
    x_ss: FloatArray
    u_ss: FloatArray
    model: LinearModel


@dataclass(frozen=True)
class RunRequest:
    """Everything a bench needs of a run request.

    Attributes
    ----------
    region : RequestRegion
    weights : Weights
    horizon : int
    state_bounds : StateBounds
    scaling : Scaling
    sample_time_s : float
        The MPC's sample time [s].
    duration_s : float
        Length of the log after the step [s].
    start_reference : ndarray, shape (2,)
    start_inputs : ndarray, shape (3,)
        Inputs held before the step [% open].
    precondition_s : float
        How long the MPC holds the start point before the step [s] (0: none).
    """

    region: RequestRegion
    weights: Weights
    horizon: int
    state_bounds: StateBounds
    scaling: Scaling
    sample_time_s: float
    duration_s: float
    start_reference: FloatArray
    start_inputs: FloatArray
    precondition_s: float = 0.0

    def controller(self, region: RequestRegion | None = None) -> RegionController:
        """The request's MPC, set up (about ``region``'s set point if given)."""
        return RegionController(
            region or self.region,
            self.weights,
            horizon=self.horizon,
            scaling=self.scaling,
            state_bounds=self.state_bounds,
        ).setup()


def _get(data: object, key: str, where: str) -> Any:
    if not isinstance(data, Mapping):
        raise InvalidInputError(f"{where} must be an object")
    if key not in data:
        raise InvalidInputError(f"{where}.{key} is missing")
    return data[key]


def _array(value: object, shape: tuple[int, ...], name: str) -> FloatArray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be numbers of shape {shape}") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name} must be finite numbers of shape {shape}, got {a.shape}")
    return a


def _bound(value: object, name: str, fill: float) -> FloatArray:
    if not isinstance(value, list | tuple) or len(value) != 4:
        raise InvalidInputError(f"{name} must be a list of 4 numbers or null")
    return np.array([fill if v is None else _array(v, (), name) for v in value], dtype=np.float64)


def _positive(value: object, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise InvalidInputError(f"{name} must be a positive number, got {value!r}")
    if not math.isfinite(value):
        raise InvalidInputError(f"{name} must be finite")
    return float(value)


def _model(data: object, sample_time: float) -> LinearModel:
    shapes = {"A": (4, 4), "B": (4, 3), "C": (2, 4), "D": (2, 3)}
    m = {k: _array(_get(data, k, "controller.model"), s, f"controller.model.{k}")
         for k, s in shapes.items()}  # fmt: skip
    return LinearModel(m["A"], m["B"], m["C"], m["D"], sample_time)


def _weights(controller: object) -> Weights:
    matrices = {k: _get(controller, k, "controller") for k in ("P", "Q", "R")}
    try:
        return Weights.from_dict(matrices)
    except (TypeError, ValueError) as exc:
        raise WeightsError(f"controller weights: {exc}") from exc


def _horizon(value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InvalidInputError(f"controller.horizon must be a positive integer, got {value!r}")
    return value


def _scaling(controller: Mapping[str, Any]) -> Scaling:
    if "scaling" not in controller:
        return SCALING  # a request written before the field: the product's scaling
    data = controller["scaling"]
    state = _array(_get(data, "state", "controller.scaling"), (4,), "controller.scaling.state")
    inp = _array(_get(data, "input", "controller.scaling"), (3,), "controller.scaling.input")
    return Scaling(state=state, input=inp)


def _state_bounds(controller: object) -> StateBounds:
    data = _get(controller, "state_bounds", "controller")
    lower = _bound(_get(data, "lower", "controller.state_bounds"),
                   "controller.state_bounds.lower", -math.inf)  # fmt: skip
    upper = _bound(_get(data, "upper", "controller.state_bounds"),
                   "controller.state_bounds.upper", math.inf)  # fmt: skip
    return StateBounds(lower, upper)


def _check_input_bounds(controller: object) -> None:
    """The request's input limits must be the MPC's own: its actuator box is fixed."""
    data = _get(controller, "input_bounds", "controller")
    for key, mine in (("lower", INPUT_LOWER), ("upper", INPUT_UPPER)):
        name = f"controller.input_bounds.{key}"
        given = _array(_get(data, key, "controller.input_bounds"), (3,), name)
        if not np.allclose(given, mine, rtol=0.0, atol=1e-9):
            raise InvalidInputError(
                f"{name} = {given.tolist()} differs from the MPC's actuator bounds "
                f"{mine.tolist()} [% open]; this bench cannot run other ones"
            )


def _scenario(request: Mapping[str, Any]) -> tuple[float, FloatArray, FloatArray, FloatArray]:
    scenario = _get(request, "scenario", "request")
    if _get(scenario, "kind", "scenario") != "step":
        raise InvalidInputError(f"scenario.kind must be 'step', got {scenario['kind']!r}")
    duration = _positive(_get(scenario, "duration_s", "scenario"), "scenario.duration_s")
    vectors = [
        _array(_get(scenario, key, "scenario"), (n,), f"scenario.{key}")
        for key, n in (("start_reference", 2), ("reference", 2), ("start_inputs", 3))
    ]
    return duration, vectors[0], vectors[1], vectors[2]


def region_from_request(request: Mapping[str, Any]) -> RunRequest:
    """Parse the region, MPC and scenario of a run request (inverse of
    :func:`run_request_controller`).

    Parameters
    ----------
    request : mapping
        A run request (docs/bench-protocol.md) with at least ``region``,
        ``operating_point``, ``controller`` and ``scenario``.

    Returns
    -------
    RunRequest

    Raises
    ------
    InvalidInputError
        A field is missing or has the wrong shape, type or value; the message names it.
    """
    index = _get(request, "region", "request")
    if isinstance(index, bool) or not isinstance(index, int) or index < 0:
        raise InvalidInputError(f"request.region must be a region index >= 0, got {index!r}")
    op = _get(request, "operating_point", "request")
    theta = _array(
        [_get(op, k, "operating_point") for k in ("engine_speed_rpm", "fuel_mg_per_cycle")],
        (2,),
        "operating_point",
    )
    controller = _get(request, "controller", "request")
    ts = _positive(_get(controller, "sample_time_s", "controller"), "controller.sample_time_s")
    _check_input_bounds(controller)
    duration, start_ref, reference, start_inputs = _scenario(request)
    region = RequestRegion(
        index=index,
        theta=theta,
        reference=reference,
        x_ss=_array(_get(controller, "x_ss", "controller"), (4,), "controller.x_ss"),
        u_ss=_array(_get(controller, "u_ss", "controller"), (3,), "controller.u_ss"),
        model=_model(_get(controller, "model", "controller"), ts),
    )
    return RunRequest(
        region=region,
        weights=_weights(controller),
        horizon=_horizon(_get(controller, "horizon", "controller")),
        state_bounds=_state_bounds(controller),
        scaling=_scaling(controller),
        sample_time_s=ts,
        duration_s=duration,
        start_reference=start_ref,
        start_inputs=start_inputs,
        precondition_s=_hold(request),
    )


def _hold(request: Mapping[str, Any]) -> float:
    """The scenario's ``precondition_s`` (0 when the request names none)."""
    value = request["scenario"].get("precondition_s", 0.0)
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= 60:
        raise InvalidInputError(f"scenario.precondition_s must be 0 … 60 s, got {value!r}")
    return float(value)
