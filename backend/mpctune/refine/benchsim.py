"""A simulated test bench: run requests of docs/bench-protocol.md in and bench logs out.

:func:`run_request_controller` writes the ``controller``, ``scenario`` and
``operating_point`` parts of a run request for one region and its weights;
:func:`region_from_request` reads them back into everything a bench needs to build the
MPC (:class:`RunRequest`).  :class:`BenchPlant` stands in for the engine on the bench: the
higher-fidelity plant (optionally with parameters offset from the twin's), run in closed
loop with that MPC and logged at the bench rate with sensor noise, returned as the JSON
upload body.

Examples
--------
>>> from mpctune.plant import default_regions
>>> request = run_request_controller(default_regions()[5], Weights.default())
>>> parsed = region_from_request(request)
>>> parsed.region.index, parsed.horizon, parsed.region.model.Ts
(5, 20, 0.02)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError, WeightsError
from mpctune.mpc import SCALING, RegionController, Scaling, StateBounds, Weights
from mpctune.mpc import spec_state_bounds as _spec_state_bounds
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER
from mpctune.plant import LinearModel, Region, feedforward
from mpctune.plant.plantset import MAX_SCALE_CHANGE, UNCERTAIN_PARAMETERS, PlantSpec
from mpctune.sim.plants import resolve_plant, simulator_for
from mpctune.sim.scenario import N_STEPS, TS, StartPoint, start_point

FloatArray = NDArray[np.float64]
JSON = dict[str, Any]

#: Units of the scenario's outputs in a run request (physical, as the MPC works).
REQUEST_OUTPUT_UNITS = {"p_im": "Pa", "egr_rate": "1"}
#: Units of an uploaded bench log.
UPLOAD_UNITS = {"p_im": "kPa", "egr_rate": "%", "u_egr": "%", "u_vgt": "%", "u_th": "%"}
#: Uncertain parameters of AirPath4 alone: the higher-fidelity plant's turbo is dynamic and
#: has no compressor-flow lag, so an offset on it would change nothing.
_AIRPATH4_ONLY = frozenset({"tau_tc"})
_TIME_TOL = 1e-9  # relative: a sample-time ratio this close to an integer is one


# --------------------------------------------------------------------------- requests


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


# --------------------------------------------------------------------------- the bench


def _whole_ratio(numerator: float, denominator: float, what: str) -> int:
    ratio = numerator / denominator
    n = round(ratio)
    if n < 1 or abs(ratio - n) > _TIME_TOL * max(1.0, ratio):
        raise InvalidInputError(
            f"{what}: {numerator:g} s / {denominator:g} s is not a whole number"
        )
    return int(n)


def offset_plant(plant: str | PlantSpec, offset: float, seed: int) -> PlantSpec:
    """``plant`` with each uncertain parameter scaled by 1 ± ``offset`` (signs drawn from
    ``seed``), as the perturbed variants of :mod:`mpctune.plant.plantset` scale them.

    Parameters
    ----------
    plant : str or PlantSpec
    offset : float
        Relative offset in [0, MAX_SCALE_CHANGE]; 0 returns the plant unchanged.
    seed : int
        Draws the signs (the same seed, the same bench).

    Examples
    --------
    >>> spec = offset_plant("wahlstrom", 0.1, seed=0)
    >>> spec.base, sorted({round(abs(f - 1.0), 12) for _, f in spec.scale})
    ('wahlstrom', [0.1])
    """
    spec = resolve_plant(plant)
    if not (0.0 <= offset <= MAX_SCALE_CHANGE):
        raise InvalidInputError(f"parameter_offset must be in [0, {MAX_SCALE_CHANGE}]")
    if offset == 0.0:
        return spec
    names = [n for n in UNCERTAIN_PARAMETERS
             if spec.base == "airpath4" or n not in _AIRPATH4_ONLY]  # fmt: skip
    signs = np.random.default_rng(seed).choice([-1.0, 1.0], size=len(names))
    scale = dict(spec.scale)
    for name, sign in zip(names, signs, strict=True):
        scale[name] = scale.get(name, 1.0) * (1.0 + float(sign) * offset)
    return dataclasses.replace(
        spec,
        name=f"{spec.name}~{offset:g}#{seed}"[:64],
        scale=tuple(sorted(scale.items())),
        description=f"{spec.name} with its uncertain parameters offset by ±{offset:g} "
        f"(seed {seed})",
    )


@dataclass(frozen=True, eq=False)
class BenchLog:
    """One simulated bench run, logged from t = 0 at the bench rate.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time since the step [s].
    y : ndarray, shape (n, 2)
        Measured (noisy) outputs (p_im [Pa], F_egr [-]).
    y_true : ndarray, shape (n, 2)
        The plant's outputs without sensor noise.
    u : ndarray, shape (n, 3)
        Commands (u_thr, u_egr, u_vgt) [% open] in effect at each sample.
    sample_time_s : float
    noise_std : tuple of float
        Sensor noise (p_im [Pa], F_egr [-]).
    bench : str
    plant : str
    """

    t: FloatArray
    y: FloatArray
    y_true: FloatArray
    u: FloatArray
    sample_time_s: float
    noise_std: tuple[float, float]
    bench: str
    plant: str

    def upload_body(self) -> JSON:
        """The JSON upload body of docs/bench-protocol.md (kPa and %)."""
        return {
            "sample_time_s": float(self.sample_time_s),
            "t0_s": 0.0,
            "signals": {
                "p_im": _floats(self.y[:, 0] / 1e3),
                "egr_rate": _floats(self.y[:, 1] * 100.0),
                "u_egr": _floats(self.u[:, 1]),
                "u_vgt": _floats(self.u[:, 2]),
                "u_th": _floats(self.u[:, 0]),
            },
            "units": dict(UPLOAD_UNITS),
            "noise_std": {
                "p_im": float(self.noise_std[0] / 1e3),
                "egr_rate": float(self.noise_std[1] * 100.0),
            },
            "bench": self.bench,
        }


@dataclass(frozen=True)
class BenchPlant:
    """A simulated bench: the higher-fidelity plant under the request's MPC.

    Parameters
    ----------
    plant : str or PlantSpec
        The engine's stand-in (default the higher-fidelity plant).
    sample_time_s : float
        Logging rate [s]; the MPC's sample time must be a whole multiple of it.
    noise_std : tuple of float
        Standard deviation of white sensor noise on (p_im [Pa], EGR rate [-]).
    parameter_offset : float
        Relative offset of the bench's uncertain parameters from the twin's
        (:func:`offset_plant`); 0 is the nominal plant.
    seed : int
        Seeds the parameter offset and, with each run's seed, the noise.
    name : str
        The bench's name in the upload.
    noisy_feedback : bool
        Feed the noisy measurements back to the MPC (default: the noise is in the log only,
        the MPC gets the state, as the ECU's filtered estimate would give it).
    precondition_s : float or None
        Before the step the same MPC holds the start reference for this long [s], from the
        plant's steady state at the request's start inputs, as a bench brings the engine to
        the start point; 0 starts from that open-loop steady state. None (default): as the
        request's scenario says. On a plant whose parameters are off the twin's, the
        open-loop start can lie on the wrong side of the reference.
    """

    plant: str | PlantSpec = "wahlstrom"
    sample_time_s: float = 0.01
    noise_std: tuple[float, float] = (500.0, 0.003)
    parameter_offset: float = 0.0
    seed: int = 0
    name: str = "benchsim"
    noisy_feedback: bool = False
    precondition_s: float | None = None

    def __post_init__(self) -> None:
        _positive(self.sample_time_s, "sample_time_s")
        hold = self.precondition_s
        if hold is not None and not (math.isfinite(hold) and hold >= 0):
            raise InvalidInputError(f"precondition_s must be >= 0, got {hold}")
        if len(self.noise_std) != 2 or not all(math.isfinite(s) and s >= 0 for s in self.noise_std):
            raise InvalidInputError("noise_std must be two finite numbers >= 0 (Pa, -)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InvalidInputError(f"seed must be an integer >= 0, got {self.seed!r}")
        self.spec()  # refuse a bad plant or offset now, not at the first run

    def spec(self) -> PlantSpec:
        """The plant this bench simulates (offset applied)."""
        return offset_plant(self.plant, float(self.parameter_offset), self.seed)

    def simulate(self, request: Mapping[str, Any], *, run_seed: int) -> BenchLog:
        """Run the request's step on the bench (see :meth:`run`)."""
        req = region_from_request(request)
        n_sub = _whole_ratio(req.sample_time_s, self.sample_time_s, "MPC / bench sample time")
        n_mpc = _whole_ratio(req.duration_s, req.sample_time_s, "duration / MPC sample time")
        n = n_mpc * n_sub + 1
        rng = np.random.default_rng([self.seed, int(run_seed)])
        noise = rng.standard_normal((n, 2)) * np.asarray(self.noise_std, dtype=np.float64)
        y_true, u = self._closed_loop(req, noise, n_sub, n_mpc)
        return BenchLog(
            t=np.arange(n, dtype=np.float64) * self.sample_time_s,
            y=y_true + noise,
            y_true=y_true,
            u=u,
            sample_time_s=float(self.sample_time_s),
            noise_std=(float(self.noise_std[0]), float(self.noise_std[1])),
            bench=self.name,
            plant=self.spec().name,
        )

    def _closed_loop(
        self, req: RunRequest, noise: FloatArray, n_sub: int, n_mpc: int
    ) -> tuple[FloatArray, FloatArray]:
        theta = req.region.theta
        ff = feedforward(req.start_reference, theta)
        start = StartPoint(x=ff.x, u=req.start_inputs, y=req.start_reference)
        sim = simulator_for(self.spec(), start, theta)
        hold_s = req.precondition_s if self.precondition_s is None else self.precondition_s
        if hold_s > 0:
            hold = replace(req.region, reference=req.start_reference, x_ss=ff.x, u_ss=ff.u)
            holder = req.controller(hold)
            for _ in range(_whole_ratio(hold_s, req.sample_time_s, "precondition")):
                sim.make_step(holder.make_step(sim.mpc_state), theta, req.sample_time_s)
        controller = req.controller()
        n = noise.shape[0]
        y, u = np.empty((n, 2)), np.empty((n, 3))
        for k in range(n_mpc + 1):
            j = k * n_sub
            y[j] = sim.outputs
            # By default the MPC gets the state as the product's loop does (full state
            # feedback, mpctune.sim.step._python_run: on an engine, the ECU's filtered state
            # estimate) and the sensor noise is in the log only.  With ``noisy_feedback`` it
            # reads the raw noisy p_im and EGR rate instead: unfiltered noise then drives the
            # actuators (a bench without the ECU's filtering; every controller jitters).
            x = sim.mpc_state
            if self.noisy_feedback:
                x[[0, 3]] += noise[j]
            u[j] = controller.make_step(x)
            if k == n_mpc:
                break
            for s in range(n_sub):
                if s > 0:
                    y[j + s], u[j + s] = sim.outputs, u[j]
                sim.make_step(u[j], theta, self.sample_time_s)
        return y, u

    def run(self, request: Mapping[str, Any], *, run_seed: int) -> JSON:
        """The JSON upload body of one run request.

        Parameters
        ----------
        request : mapping
            A run request (docs/bench-protocol.md).
        run_seed : int
            Seeds this run's sensor noise with :attr:`seed` (use the run's id, so a re-run
            uploads the same log).

        Returns
        -------
        dict
            ``sample_time_s``, ``t0_s`` = 0, ``signals`` (p_im [kPa], egr_rate [%], u_egr,
            u_vgt, u_th [%]) from t = 0 to the scenario's duration, ``units``, ``noise_std``
            and ``bench``.  The same seeds give the same body.
        """
        return self.simulate(request, run_seed=run_seed).upload_body()
