"""Region entries: what a region's controller does when the engine jumps into its cell.

A step response starts at the region's own steady state.  On a drive cycle the region's
controller also takes over at every switch into its cell, with the plant still at another
cell's state: a gear shift, a tip-in, a fuel cut.  On the engine stand-in, weights tuned on
step responses can bang the actuators from limit to limit there for seconds where the default
weights settle within one (the transfer benchmark's seed 1: at the EUDC's gear shifts into
region 0 the EGR rate swings to 0.88 against a reference of 0.19).

The repair scores a region's weights on *entry manoeuvres* that are not the validation cycle:
from every other region's grid point (held :data:`HOLD_FROM_S`, the plant starting at its
feedforward steady state), a jump to the region's grid point (held :data:`HOLD_IN_S`), one
after another (:func:`entry_profile`).  Its error is the squared EGR-rate error summed over the
samples where the region is active, i.e. after each entry (:func:`entry_errors`).

:func:`repair_entries`: a region whose entry error with its weights is larger than with the
default weights (the other regions as given) is searched over ``n`` knob settings about its
weights (:mod:`mpctune.tuning.knobs`, every weight within ``factor``) and the steps toward the
default weights (:func:`~mpctune.tuning.polish.toward_default`); the setting kept is the one
with the lowest step-response cost among those that enter at least as well as the default
weights (and keep the boost entry error within ``1 + tolerance`` of the larger of the two),
the default weights themselves included — if it keeps at least ``min_kept`` of the region's
step-response gain over the default weights.  Otherwise the weights stay: entries from
every grid point are a stricter test than a drive cycle, and the drive-cycle fallback
decides then whether the set needs them moved.

Measured on the transfer benchmark's seed 1 (``bench/transfer.py --seed 1``, 64 settings,
six minutes on two workers), the repair does not pay yet, which is why the polish does not
run it: it repaired regions 0, 1 and 5 keeping 76-96 % of their gains and lowered the EUDC
EGR-rate ratio on the engine stand-in from 1.66 to 1.61 without seeing the cycle, but the
fallback still had to take region 0 to the default weights, and the final figures stayed
where the fallback alone leaves them (11/12 regions improved, median gap closed 0.69 against
0.71).  The entries rank settings like the EUDC only loosely (Spearman ρ = 0.67 between the
two errors of region 0 over 68 settings), and they are stricter than it in regions 9-11,
which the EUDC barely enters.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc import OffsetFree, Weights
from mpctune.plant import SAMPLE_TIME, default_regions
from mpctune.plant.plantset import PlantSpec
from mpctune.tuning.knobs import N_KNOBS, TrustRegion, apply_knobs
from mpctune.tuning.objectives import ResponseObjective
from mpctune.tuning.polish import _cycle_on, _polish_score, _record, toward_default

FloatArray = NDArray[np.float64]

#: Time at the other region's grid point before each entry [s].
HOLD_FROM_S = 2.0
#: Time at the region's grid point after each entry [s].
HOLD_IN_S = 2.0
#: Largest factor the repair's knob settings move any weight by.
ENTRY_FACTOR = 10.0
#: The powers of ``toward_default`` the repair tries beside the knob settings.
ENTRY_POWERS = (0.5, 0.25)
#: Share of a region's step-response gain over the default weights a repair must keep.
ENTRY_MIN_KEPT = 0.5


def entry_profile(index: int, *, dt: float = SAMPLE_TIME) -> SimpleNamespace:
    """The entry manoeuvres of region ``index``: from each other region's grid point (in
    index order), hold :data:`HOLD_FROM_S`, then jump to region ``index``'s grid point and
    hold :data:`HOLD_IN_S` (a drive profile for :func:`mpctune.sim.cycle_run`)."""
    regions = default_regions().regions
    if not any(int(r.index) == index for r in regions):
        raise InvalidInputError(f"no region {index}")
    into = next(r.theta for r in regions if int(r.index) == index)
    n_from, n_in = round(HOLD_FROM_S / dt), round(HOLD_IN_S / dt)
    theta = np.vstack(
        [
            np.vstack([np.tile(r.theta, (n_from, 1)), np.tile(into, (n_in, 1))])
            for r in regions
            if int(r.index) != index
        ]
    ).astype(np.float64)
    return SimpleNamespace(
        t=dt * np.arange(len(theta)), n_e=theta[:, 0].copy(), u_delta=theta[:, 1].copy()
    )


def entry_errors(run: Any, index: int) -> FloatArray:
    """(boost [kPa²], EGR rate) squared tracking errors of a cycle run, summed over the
    samples where region ``index`` is active."""
    mine = run.region_index == index
    e = (run.y[mine] - run.reference[mine]) ** 2
    return np.array([e[:, 0].sum() / 1e6, e[:, 1].sum()], dtype=np.float64)


@dataclass(frozen=True)
class EntryRepair:
    """The entry check of one region, and its repair when it needed one.

    ``egr_before``, ``egr_default``, ``egr_after``: the entry EGR-rate error (squared, summed)
    with its weights, with the default weights and with the weights kept; ``cost_before``,
    ``cost_after``: their step-response cost; ``repaired`` when the weights changed;
    ``evaluations`` the settings scored (0 when the region entered well already).
    """

    region_index: int
    egr_before: float
    egr_default: float
    egr_after: float
    cost_before: float
    cost_after: float
    repaired: bool
    evaluations: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return _record(self)


def repair_entry(
    index: int,
    weights: Mapping[int, Weights],
    *,
    plant: PlantSpec,
    region_cost: Callable[[Sequence[Weights]], FloatArray],
    n: int = 64,
    factor: float = ENTRY_FACTOR,
    tolerance: float = 0.05,
    min_kept: float = ENTRY_MIN_KEPT,
    seed: int = 0,
    offset_free: OffsetFree | None = None,
) -> tuple[Weights, EntryRepair]:
    """Repair region ``index``'s entries on ``plant`` (module docstring).

    Parameters
    ----------
    index : int
        The region repaired (a key of ``weights``).
    weights : mapping region index → Weights
        The set (regions not given run the default weights).
    plant : PlantSpec
        The engine stand-in.
    region_cost : callable (sequence of Weights) → costs
        The region's step-response cost of each candidate (lower is better).
    n : int
        Knob settings tried (≥ 1) when the region enters worse than the default weights.
    factor : float
        Box of the knob settings (> 1).
    tolerance : float
        Largest relative growth of the boost entry error over the larger of the weights' and
        the default weights'.
    min_kept : float
        Share in [0, 1] of the region's step-response gain over the default weights the
        setting must keep; when none that enters well does, the weights stay (the drive-cycle
        fallback then decides whether the set needs them moved).
    seed : int
        Random stream (with the region index).
    offset_free : OffsetFree, optional
        The controller option of the set.

    Returns
    -------
    (Weights, EntryRepair)
        The region's weights kept, and the record.
    """
    if n < 1:
        raise InvalidInputError(f"entry repair: need n ≥ 1, got {n}")
    if not tolerance >= 0.0:
        raise InvalidInputError(f"entry repair: need tolerance ≥ 0, got {tolerance}")
    if not 0.0 <= min_kept <= 1.0:
        raise InvalidInputError(f"entry repair: need 0 ≤ min_kept ≤ 1, got {min_kept}")
    run = _cycle_on(plant, offset_free, entry_profile(index))
    tuned = weights[index]

    def errors(w: Weights) -> FloatArray:
        return entry_errors(run({**weights, index: w}), index)

    before, default = errors(tuned), errors(Weights.default())
    cost_before = float(region_cost([tuned])[0])

    def outcome(
        w: Weights, egr: float, cost: float, evaluations: int
    ) -> tuple[Weights, EntryRepair]:
        record = EntryRepair(
            index, float(before[1]), float(default[1]), egr, cost_before, cost,
            w is not tuned, evaluations,
        )  # fmt: skip
        return w, record

    if before[1] <= default[1]:
        return outcome(tuned, float(before[1]), cost_before, 0)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, 77)))
    settings = TrustRegion(factor).candidates(rng, n, np.zeros(N_KNOBS))
    trials = [apply_knobs(tuned, a) for a in settings]
    trials += [toward_default(tuned, s) for s in ENTRY_POWERS]
    found = np.array([errors(w) for w in trials] + [default])
    trials.append(Weights.default())
    boost_limit = (1.0 + tolerance) * max(before[0], default[0])
    eligible = (found[:, 1] <= default[1]) & (found[:, 0] <= boost_limit)
    eligible[-1] = True  # the default weights always qualify
    costs = np.asarray(region_cost(trials), dtype=np.float64)
    best = int(np.flatnonzero(eligible)[np.argmin(costs[eligible])])
    gain = max(float(costs[-1]) - cost_before, 0.0)
    if costs[best] > cost_before + (1.0 - min_kept) * gain:  # too dear: the weights stay
        return outcome(tuned, float(before[1]), cost_before, len(trials))
    return outcome(trials[best], float(found[best, 1]), float(costs[best]), len(trials))


def repair_entries(
    regions: Sequence[Any],
    objective: ResponseObjective,
    weights: Mapping[int, Weights],
    *,
    target: PlantSpec,
    n: int = 64,
    seed: int = 0,
    map_regions: Callable[..., Any] = map,
) -> tuple[dict[int, Weights], list[EntryRepair]]:
    """:func:`repair_entry` of every region of ``regions`` against the set as given, with the
    polish objective on ``target`` as the step-response cost; the repaired weights are then
    taken together (``map_regions`` as in :func:`~mpctune.tuning.polish.polish_set`)."""
    runs = map_regions(
        _repair_one, regions, [objective] * len(regions), [dict(weights)] * len(regions),
        [target] * len(regions), [n] * len(regions), [seed] * len(regions),
    )  # fmt: skip
    current, records = dict(weights), []
    for w, record in runs:
        current[record.region_index] = w
        records.append(record)
    return current, records


def _repair_one(
    region: Any, objective: ResponseObjective, weights: dict[int, Weights], target: PlantSpec,
    n: int, seed: int,
) -> tuple[Weights, EntryRepair]:  # fmt: skip
    plants = objective.plant_set
    score = _polish_score(objective, region, plants, plants.names.index(target.name))
    return repair_entry(
        int(region.index), weights, plant=target, region_cost=score, n=n, seed=seed,
        offset_free=objective.offset_free,
    )  # fmt: skip
