"""A simulated test bench: run requests of docs/bench-protocol.md in and bench logs out.

:class:`BenchPlant` stands in for the engine on the bench: it reads a run request
(:func:`mpctune.refine.requests.region_from_request`) and runs the higher-fidelity plant
(optionally with parameters offset from the twin's, :func:`offset_plant`) in closed loop
with the request's MPC, logged at the bench rate with sensor noise (:class:`BenchLog`) and
returned as the JSON upload body.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.plant import feedforward
from mpctune.plant.plantset import MAX_SCALE_CHANGE, UNCERTAIN_PARAMETERS, PlantSpec
from mpctune.refine.requests import JSON, RunRequest, _floats, _positive, region_from_request
from mpctune.sim.plants import resolve_plant, simulator_for
from mpctune.sim.scenario import StartPoint

FloatArray = NDArray[np.float64]

#: Units of an uploaded bench log.
UPLOAD_UNITS = {"p_im": "kPa", "egr_rate": "%", "u_egr": "%", "u_vgt": "%", "u_th": "%"}
#: Uncertain parameters of AirPath4 alone: the higher-fidelity plant's turbo is dynamic and
#: has no compressor-flow lag, so an offset on it would change nothing.
_AIRPATH4_ONLY = frozenset({"tau_tc"})
_TIME_TOL = 1e-9  # relative: a sample-time ratio this close to an integer is one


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
