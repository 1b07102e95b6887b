"""Closed-loop step responses of a region's MPC (the function the tuner optimises)."""

from __future__ import annotations

import itertools
import multiprocessing
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from mpctune.compilation import compile_notice
from mpctune.errors import InvalidInputError
from mpctune.mpc import OffsetFree, QPStats, RegionController, StateBounds, Weights
from mpctune.mpc.controller import SolverName
from mpctune.plant.plantset import PlantSpec
from mpctune.sim.plants import compiled_plant, resolve_plant, simulator_for
from mpctune.sim.scenario import (
    N_STEPS,
    START_OFFSET,
    TS,
    RegionRef,
    StartPoint,
    normalise,
    start_point,
)

if TYPE_CHECKING:
    import plotly.graph_objects as go

    from mpctune.features import Features

FloatArray = NDArray[np.float64]

#: Fewest responses per worker process for :func:`step_responses` to fan out.
#: Measured 2026-12-17 (2 shared cores): starting 2 spawned workers costs 8–15 s of wall time
#: (imports, cached kernels), one response 4.6–5 ms CPU; n = 3000 took 50.8 s on 2 workers
#: against 43.7 s in-process, n = 6000 76.7 s against 110.7 s (load 7–8).  Break-even is
#: ≈ 3000–4000 responses, i.e. ≈ 2000 per worker (32 made every batch ≥ 64 pay the spawn).
MIN_PER_WORKER = 2000


@dataclass(frozen=True, eq=False)
class StepResponse:
    """One closed-loop step response (samples k = 0 … 250, t = k·Ts).

    Attributes
    ----------
    t : ndarray, shape (251,)
        Time [s], 0 … 5.
    y : ndarray, shape (251, 2)
        Outputs (p_im [Pa], F_egr [-]).
    y_norm : ndarray, shape (251, 2)
        ``(y − y0) / (reference − y0)``: 0 at t = 0, 1 on the reference.
    reference : ndarray, shape (2,)
        r(θ♯) (p_im [Pa], F_egr [-]), constant for t ≥ 0.
    y0 : ndarray, shape (2,)
        Outputs at t = 0 (the start steady state).
    u : ndarray, shape (251, 3)
        Inputs [% open]; ``u[k]`` is held over [t_k, t_{k+1}) (the last row is the command
        at the final state).
    x : ndarray, shape (251, 4)
        The MPC's state (p_im, p_em, W_c, F_egr) at each sample (on the higher-fidelity
        plant W_c is its compressor flow and F_egr its EGR rate x_egr).
    region_index : int
    theta : ndarray, shape (2,)
    weights : Weights
    plant : str
        The plant's name (:attr:`mpctune.plant.PlantSpec.name`).
    stats : QPStats
        How each sample's QP was solved (failed solves are counted there).
    """

    t: FloatArray
    y: FloatArray
    y_norm: FloatArray
    reference: FloatArray
    y0: FloatArray
    u: FloatArray
    x: FloatArray
    region_index: int
    theta: FloatArray
    weights: Weights
    plant: str
    stats: QPStats

    @cached_property
    def features(self) -> Features:
        """The response's features in the default set (``mpctune.features.EXTENDED``).

        Examples
        --------
        >>> from mpctune.plant import default_regions
        >>> resp = step_response(default_regions()[5], Weights.default())
        >>> resp.features["y1_settling_time"] < 5.0
        True
        """
        # features sits above sim in the layering (docs/interfaces.md): imported on use, so
        # importing sim never imports features and the one-way graph holds at import time.
        from mpctune.features import response_features

        return response_features(self)

    def plot(
        self, *others: StepResponse, labels: Sequence[str] | None = None, title: str | None = None
    ) -> go.Figure:
        """A plotly figure of this response (and ``others``, e.g. before/after tuning).

        Both outputs normalised (0 at the step, 1 = reference) with the dashed reference and
        the ±1 % settling band the features measured; the inputs [% open] in a second row.
        See :func:`mpctune.plotting.response_figure`.
        """
        # The plotting layer sits above sim and features: imported on use (see ``features``).
        from mpctune.plotting import response_figure

        return response_figure([self, *others], labels=labels, title=title)


def _holder(region: RegionRef, start: StartPoint) -> RegionRef:
    """The region's data about the start point: the MPC that holds it before the step."""
    reference = np.asarray(region.reference, dtype=np.float64)
    return replace(region, reference=reference + START_OFFSET, x_ss=start.x, u_ss=start.u)  # type: ignore[type-var]


def _compiled_run(
    controllers: list[RegionController],
    spec: PlantSpec,
    region: RegionRef,
    start: StartPoint,
    n_hold: int,
) -> tuple[FloatArray, FloatArray]:
    from mpctune.sim.loop import LoopSchedule, run_compiled_loop, run_switched_loop

    theta = np.asarray(region.theta, dtype=np.float64)
    plant = compiled_plant(spec, start, theta, TS)
    if not n_hold:
        res = run_compiled_loop(
            controllers[0],
            plant.x0,
            theta,
            n_steps=N_STEPS,
            dt=TS,
            params=plant.params,
            plant=plant,
        )
        return res.x, res.u
    # Samples 0 … n_hold − 1: the holder at the start point; then the step.
    n = n_hold + N_STEPS + 1
    held = [n_hold, N_STEPS + 1]
    schedule = LoopSchedule(
        theta=np.ascontiguousarray(np.tile(theta, (n, 1))),
        region=np.repeat(np.array([1, 0], dtype=np.int64), held),
        x_ref=np.ascontiguousarray(np.repeat([start.x, region.x_ss], held, axis=0)),
        u_ref=np.ascontiguousarray(np.repeat([start.u, region.u_ss], held, axis=0)),
    )
    res = run_switched_loop(controllers, plant, schedule, dt=TS)
    return res.x[n_hold:], res.u[n_hold:]


def _python_run(
    controllers: list[RegionController],
    spec: PlantSpec,
    region: RegionRef,
    start: StartPoint,
    n_hold: int,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    theta = np.asarray(region.theta, dtype=np.float64)
    sim = simulator_for(spec, start, theta)
    for _ in range(n_hold):
        sim.make_step(controllers[1].make_step(sim.mpc_state), theta, TS)
    controller = controllers[0]
    x = np.zeros((N_STEPS + 1, 4))
    y = np.zeros((N_STEPS + 1, 2))
    u = np.zeros((N_STEPS + 1, 3))
    for k in range(N_STEPS + 1):
        x[k] = sim.mpc_state
        y[k] = sim.outputs
        u[k] = controller.make_step(x[k])
        if k < N_STEPS:
            sim.make_step(u[k], theta, TS)
    return x, y, u


def hold_steps(precondition_s: float) -> int:
    """MPC samples of a ``precondition_s`` hold (InvalidInputError unless a whole number
    of samples ≥ 0)."""
    n = round(precondition_s / TS)
    if not (np.isfinite(precondition_s) and n >= 0 and abs(n * TS - precondition_s) < 1e-9):
        raise InvalidInputError(
            f"precondition_s: a whole number of {TS} s samples >= 0, got {precondition_s}"
        )
    return int(n)


def step_response(
    region: RegionRef,
    weights: Weights,
    *,
    plant: str | PlantSpec = "airpath4",
    horizon: int = 20,
    solver: SolverName = "auto",
    compiled: bool = True,
    state_bounds: StateBounds | None = None,
    offset_free: OffsetFree | None = None,
    precondition_s: float = 0.0,
) -> StepResponse:
    """The spec's 5 s closed-loop step response of one region under ``weights``.

    Parameters
    ----------
    region : Region
    weights : Weights
    plant : str or PlantSpec
        A name of :data:`mpctune.plant.NAMED_PLANTS` or a spec.  AirPath4 starts at its
        steady state for r(θ♯) + (10 kPa, −0.03); the other plants at their own steady
        state for the same (AirPath4 feedforward) inputs (an AirPath4 variant that scales
        no parameter: AirPath4's), so their y0 may differ slightly and the normalisation
        uses it.
    horizon : int
    solver : {"auto", "osqp"}
        See :class:`mpctune.mpc.RegionController`.
    compiled : bool
        With ``solver="auto"``, run the numba closed loop on any plant (the Python loop's
        result: bit for bit on AirPath4, to rounding on the others; much faster).
    state_bounds : StateBounds, optional
        The MPC's soft state bounds; default the spec's.
    offset_free : OffsetFree, optional
        Run the offset-free controller (:mod:`mpctune.mpc.offsetfree`); default the
        paper's.
    precondition_s : float
        Before the step, the same MPC about the start point (r(θ♯) + START_OFFSET and its
        feedforward) holds the plant there for this long [s], as a test bench brings the
        engine to the start point; then t = 0 is the step.  On a plant that is not the
        design model the open-loop start at the design model's inputs can lie far from the
        start point (even beyond the reference); held, it is off only by the controller's
        steady offset.  0 (the spec's scenario): start at that open-loop steady state.

    Returns
    -------
    StepResponse

    Notes
    -----
    Deterministic: the same arguments give bit-identical results.

    Examples
    --------
    >>> from mpctune.plant import default_regions
    >>> resp = step_response(default_regions()[5], Weights.default())
    >>> resp.y_norm.shape, resp.stats.n_solves
    ((251, 2), 251)
    """
    spec = resolve_plant(plant)
    n_hold = hold_steps(precondition_s)
    start = start_point(region)
    with compile_notice():  # the first call in a fresh environment compiles the kernels
        controllers = [
            RegionController(
                r,
                weights,
                horizon=horizon,
                solver=solver,
                state_bounds=state_bounds,
                offset_free=offset_free,
            ).setup()
            for r in ([region, _holder(region, start)] if n_hold else [region])
        ]
        if solver == "auto" and compiled:
            x, u = _compiled_run(controllers, spec, region, start, n_hold)
            y = x[:, [0, 3]].copy()
        else:
            x, y, u = _python_run(controllers, spec, region, start, n_hold)
        controller = controllers[0]
    reference = np.array(region.reference, dtype=np.float64)
    return StepResponse(
        t=np.arange(N_STEPS + 1, dtype=np.float64) * TS,
        y=y,
        y_norm=normalise(y, reference),
        reference=reference,
        y0=y[0].copy(),
        u=u,
        x=x,
        region_index=int(region.index),
        theta=np.array(region.theta, dtype=np.float64),
        weights=weights,
        plant=spec.name,
        stats=controller.stats,
    )


def _run_chunk(args: tuple[list[Any], list[Weights], dict[str, Any]]) -> list[StepResponse]:
    regions, weights, kwargs = args
    return [step_response(r, w, **kwargs) for r, w in zip(regions, weights, strict=True)]


def step_responses(
    regions: RegionRef | Sequence[RegionRef],
    weights_list: Sequence[Weights],
    *,
    n_jobs: int = 1,
    plant: str | PlantSpec = "airpath4",
    horizon: int = 20,
    solver: SolverName = "auto",
    offset_free: OffsetFree | None = None,
    precondition_s: float = 0.0,
) -> list[StepResponse]:
    """Step responses of many (region, weights) pairs, optionally over processes.

    Parameters
    ----------
    regions : Region or sequence of Region
        One region for all weights, or one per entry of ``weights_list``.
    weights_list : sequence of Weights
    n_jobs : int
        Worker processes; 1 runs in this process, −1 uses every CPU.  Processes are used
        only with at least ``MIN_PER_WORKER`` responses per worker (a response takes ~5 ms
        and starting the workers ~10 s; below that they cost more than they save).
    plant, horizon, solver, offset_free, precondition_s :
        As :func:`step_response`.

    Returns
    -------
    list of StepResponse
        In the order of ``weights_list``; identical whatever ``n_jobs``.
    """
    weights = list(weights_list)
    region_list = list(regions) if isinstance(regions, Sequence) else [regions] * len(weights)
    if len(region_list) != len(weights):
        raise InvalidInputError(
            f"{len(region_list)} regions for {len(weights)} weights: give one or one each"
        )
    kwargs: dict[str, Any] = {
        "plant": plant,
        "horizon": horizon,
        "solver": solver,
        "offset_free": offset_free,
        "precondition_s": precondition_s,
    }
    workers = (os.cpu_count() or 1) if n_jobs == -1 else max(1, int(n_jobs))
    workers = min(workers, len(weights) // MIN_PER_WORKER)
    if workers <= 1:
        return _run_chunk((region_list, weights, kwargs))
    bounds = np.linspace(0, len(weights), workers + 1).astype(int)
    chunks = [(region_list[a:b], weights[a:b], kwargs) for a, b in itertools.pairwise(bounds)]
    # spawn, not fork: callers (job workers) run threads, which a fork would not carry over.
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        parts = list(pool.map(_run_chunk, chunks))
    return [resp for part in parts for resp in part]
