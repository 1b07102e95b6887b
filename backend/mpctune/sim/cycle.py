"""Drive-cycle runs: the switched MPC over the EUDC on either plant, with tracking errors."""

from __future__ import annotations

import functools
import hashlib
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc import OffsetFree, QPStats, SwitchedMPC, Weights
from mpctune.mpc.controller import SolverName
from mpctune.mpc.switched import FeedforwardMapLike, RegionSetLike
from mpctune.plant.plantset import PlantSpec
from mpctune.sim.plants import compiled_plant, resolve_plant, simulator_for
from mpctune.sim.scenario import StartPoint

FloatArray = NDArray[np.float64]


class DriveProfileLike(Protocol):
    """What a cycle run needs of :class:`mpctune.plant.DriveProfile`."""

    @property
    def t(self) -> FloatArray: ...

    @property
    def n_e(self) -> FloatArray: ...

    @property
    def u_delta(self) -> FloatArray: ...


@dataclass(frozen=True)
class Tracking:
    """Tracking errors ``y − r`` over a cycle.

    Attributes
    ----------
    boost_rms_kpa, boost_max_kpa : float
        RMS and max |p_im − p_im,ref| [kPa].
    egr_rms, egr_max : float
        RMS and max |F_egr − F_egr,ref| [-].
    """

    boost_rms_kpa: float
    boost_max_kpa: float
    egr_rms: float
    egr_max: float

    def to_dict(self) -> dict[str, float]:
        """JSON-ready values."""
        return {
            "boost_rms_kpa": self.boost_rms_kpa,
            "boost_max_kpa": self.boost_max_kpa,
            "egr_rms": self.egr_rms,
            "egr_max": self.egr_max,
        }


def tracking_errors(y: FloatArray, reference: FloatArray) -> Tracking:
    """RMS and max tracking errors of outputs ``y`` (n, 2) against ``reference`` (n, 2)."""
    e = np.asarray(y) - np.asarray(reference)
    return Tracking(
        boost_rms_kpa=float(np.sqrt(np.mean(e[:, 0] ** 2)) / 1e3),
        boost_max_kpa=float(np.max(np.abs(e[:, 0])) / 1e3),
        egr_rms=float(np.sqrt(np.mean(e[:, 1] ** 2))),
        egr_max=float(np.max(np.abs(e[:, 1]))),
    )


@dataclass(frozen=True, eq=False)
class CycleRun:
    """A switched-MPC drive-cycle run, sampled at the profile's time steps (n samples).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time [s].
    y : ndarray, shape (n, 2)
        Outputs (p_im [Pa], F_egr [-]).
    reference : ndarray, shape (n, 2)
        r(θ(t)) from the dense feedforward map.
    u : ndarray, shape (n, 3)
        Inputs [% open] held over each sample.
    x : ndarray, shape (n, 4)
        MPC state at each sample.
    theta : ndarray, shape (n, 2)
        Operating point (n_e [rpm], u_δ [mg/cycle]).
    region_index : ndarray of int, shape (n,)
        Active region at each sample.
    tracking : Tracking
    stats : QPStats
    plant : str
    """

    t: FloatArray
    y: FloatArray
    reference: FloatArray
    u: FloatArray
    x: FloatArray
    theta: FloatArray
    region_index: NDArray[np.int64]
    tracking: Tracking
    stats: QPStats
    plant: str

    @property
    def n_switches(self) -> int:
        """How often the active region changed."""
        return int(np.count_nonzero(np.diff(self.region_index)))


@functools.cache
def _default_feedforward_map() -> FeedforwardMapLike:
    from mpctune.plant import FeedforwardMap

    return FeedforwardMap()


def _defaults(
    regions: RegionSetLike | None,
    feedforward_map: FeedforwardMapLike | None,
    profile: DriveProfileLike | None,
) -> tuple[RegionSetLike, FeedforwardMapLike, DriveProfileLike]:
    import mpctune.plant as plant_pkg

    mod: Any = plant_pkg
    regs = regions if regions is not None else mod.default_regions()
    ffm = feedforward_map if feedforward_map is not None else _default_feedforward_map()
    prof = profile if profile is not None else mod.eudc_profile()
    return regs, ffm, prof


@dataclass(frozen=True, eq=False)
class _PointTables:
    """Per distinct operating point of a profile: the active region and the feedforward
    (x_r, u_r, r); ``where`` maps each sample to its point.  It keeps the region set and the
    map it was computed with, so a cache hit is checked by identity."""

    regs: RegionSetLike
    ffm: FeedforwardMapLike
    where: NDArray[np.int64]
    region: NDArray[np.int64]
    x_ref: FloatArray
    u_ref: FloatArray
    ref: FloatArray


#: The last few profiles' point tables (they depend on the profile, not on the weights, and
#: are about half of a drive cycle's time when computed again for every run).
_POINT_TABLES: OrderedDict[tuple[int, int, tuple[int, ...], bytes], _PointTables] = OrderedDict()
_POINT_TABLES_KEPT = 4


def _point_tables(regs: RegionSetLike, ffm: FeedforwardMapLike, theta: FloatArray) -> _PointTables:
    key = (id(regs), id(ffm), theta.shape, hashlib.sha1(theta.tobytes()).digest())
    hit = _POINT_TABLES.get(key)
    if hit is not None and hit.regs is regs and hit.ffm is ffm:
        _POINT_TABLES.move_to_end(key)
        return hit
    points, where = np.unique(theta, axis=0, return_inverse=True)
    ff = [ffm.at(th) for th in points]
    tables = _PointTables(
        regs=regs,
        ffm=ffm,
        where=where.ravel(),
        region=np.array([int(regs.nearest(th).index) for th in points], dtype=np.int64),
        x_ref=np.array([f[0] for f in ff], dtype=np.float64),
        u_ref=np.array([f[1] for f in ff], dtype=np.float64),
        ref=np.array([f[2] for f in ff], dtype=np.float64),
    )
    _POINT_TABLES[key] = tables
    while len(_POINT_TABLES) > _POINT_TABLES_KEPT:
        _POINT_TABLES.popitem(last=False)
    return tables


def _python_cycle(
    mpc: SwitchedMPC, spec: PlantSpec, theta: FloatArray, start: StartPoint, dt: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, NDArray[np.int64]]:
    """Sample-by-sample loop of the switched MPC on any plant (the reference path)."""
    sim = simulator_for(spec, start, theta[0])
    n = len(theta)
    x, y = np.zeros((n, 4)), np.zeros((n, 2))
    u, ref = np.zeros((n, 3)), np.zeros((n, 2))
    active = np.zeros(n, dtype=np.int64)
    for k in range(n):
        x[k], y[k] = sim.mpc_state, sim.outputs
        u[k] = mpc.make_step(x[k], theta[k])
        ref[k], active[k] = mpc.reference, mpc.active_index
        if k < n - 1:
            sim.make_step(u[k], theta[k], dt)
    return x, y, u, ref, active


def _compiled_cycle(
    mpc: SwitchedMPC,
    spec: PlantSpec,
    regs: RegionSetLike,
    ffm: FeedforwardMapLike,
    theta: FloatArray,
    start: StartPoint,
    dt: float,
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.int64]]:
    """The same loop, compiled, with region and feedforward precomputed per θ (cached per
    profile: :func:`_point_tables`)."""
    from mpctune.sim.loop import LoopSchedule, run_switched_loop

    tables = _point_tables(regs, ffm, theta)
    where = tables.where
    order = list(mpc.controllers)  # region indices in controller order
    slot = {idx: j for j, idx in enumerate(order)}
    schedule = LoopSchedule(
        theta=np.ascontiguousarray(theta),
        region=np.array([slot[i] for i in tables.region], dtype=np.int64)[where],
        x_ref=np.ascontiguousarray(tables.x_ref[where]),
        u_ref=np.ascontiguousarray(tables.u_ref[where]),
    )
    res = run_switched_loop(
        [mpc.controllers[i] for i in order],
        compiled_plant(spec, start, theta[0], dt),
        schedule,
        dt=dt,
    )
    return res.x, res.u, tables.ref[where], tables.region[where]


def cycle_run(
    weights_by_region: Mapping[int, Weights] | Sequence[Weights],
    *,
    plant: str | PlantSpec = "airpath4",
    profile: DriveProfileLike | None = None,
    regions: RegionSetLike | None = None,
    feedforward_map: FeedforwardMapLike | None = None,
    horizon: int = 20,
    solver: SolverName = "auto",
    compiled: bool = True,
    offset_free: OffsetFree | None = None,
) -> CycleRun:
    """Run the switched MPC over a drive profile (default the EUDC) on ``plant``.

    Parameters
    ----------
    weights_by_region : mapping region index → Weights, or sequence indexed by region
    plant : str or PlantSpec
        A name of :data:`mpctune.plant.NAMED_PLANTS` or a spec (started as in
        :func:`mpctune.sim.step_response`, at the first operating point).
    profile : DriveProfile, optional
        Default :func:`mpctune.plant.eudc_profile` (Ts = 20 ms).
    regions : RegionSet, optional
        Default :func:`mpctune.plant.default_regions`.
    feedforward_map : FeedforwardMap, optional
        Dense (x_r*, u_r*, r) map; default :class:`mpctune.plant.FeedforwardMap`.
    horizon, solver :
        As :class:`mpctune.mpc.RegionController`.
    compiled : bool
        With ``solver="auto"``, precompute the active region and the feedforward point of
        every sample and run the numba closed loop on any plant (the result of the
        sample-by-sample :class:`~mpctune.mpc.SwitchedMPC` loop, about 20× faster).
    offset_free : OffsetFree, optional
        Offset-free controllers (one disturbance estimate carried over region switches);
        default the paper's.

    Returns
    -------
    CycleRun
        The plant starts at the feedforward steady state of the first operating point.
    """
    spec = resolve_plant(plant)
    regs, ffm, prof = _defaults(regions, feedforward_map, profile)
    t = np.asarray(prof.t, dtype=np.float64)
    theta = np.column_stack([prof.n_e, prof.u_delta]).astype(np.float64)
    if t.ndim != 1 or len(t) < 2 or theta.shape != (len(t), 2):
        raise InvalidInputError("profile needs matching 1-D t, n_e, u_delta of length >= 2")
    dt = float(t[1] - t[0])
    mpc = SwitchedMPC(
        regs,
        weights_by_region,
        feedforward_map=ffm,
        horizon=horizon,
        solver=solver,
        offset_free=offset_free,
    ).setup()
    x_r, u_r, r0 = ffm.at(theta[0])
    start = StartPoint(x=np.asarray(x_r), u=np.asarray(u_r), y=np.asarray(r0))
    if solver == "auto" and compiled:
        x, u, ref, active = _compiled_cycle(mpc, spec, regs, ffm, theta, start, dt)
        y = x[:, [0, 3]].copy()
    else:
        x, y, u, ref, active = _python_cycle(mpc, spec, theta, start, dt)
    return CycleRun(
        t=t,
        y=y,
        reference=ref,
        u=u,
        x=x,
        theta=theta,
        region_index=active,
        tracking=tracking_errors(y, ref),
        stats=mpc.stats,
        plant=spec.name,
    )
