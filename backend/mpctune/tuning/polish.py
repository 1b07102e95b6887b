"""Polishing tuned weights on the plant they are meant for (the engine stand-in).

A search over a plant set (:class:`~mpctune.plant.plantset.PlantSet`) finds weights that are
good on average over its plants; the set's higher-fidelity plant — the one that stands in for
the engine — is only one of them.  The polish is a local second stage on that *target*
plant, in three steps:

1. **Per region** (:func:`polish_region`): the eight calibration knobs of
   :mod:`mpctune.tuning.knobs` about the tuned weights, in the box |a| ≤ ln(``factor``) (no
   weight moves by more than ``factor``), scored by the same objective on the target plant
   plus the objective's guard over every plant of the set (a candidate's excess over the
   default weights on any plant is added, and a hard failure on any plant scores the
   failure cost).  ``n`` scrambled-Sobol settings (half about the tuned weights, half over
   the box), then ``n/2`` about the best of them; the tuned weights are kept unless a
   setting scores lower.
2. **Over the set** (:func:`cycle_guard`): a step response is one scenario; a region's
   controller also runs wherever the drive cycle takes the engine in its cell (the EUDC
   idles in region 0's cell at 600-750 rpm, far from its grid point) and across region
   switches.  The regions' polishes are taken one at a time (largest gain first), each
   region's few best settings in turn, and a setting is kept only if the drive cycle on the
   target plant with it still tracks as the rule of :func:`cycle_guard` asks: boost and
   EGR rate within ``tolerance`` of the unpolished set, EGR rate no worse than the default
   weights' (the deployment rule).
3. **Fallback** (:func:`cycle_fallback`): a polish may never make a set worse on the drive
   cycle, but a search's set can arrive worse than the default weights there already (on the
   transfer benchmark's seed 1 its EUDC EGR-rate RMS error was 1.88× the default's, 1.66× after
   the polish).  Then the regions whose cells carry the most cycle error above the default's
   are moved, one step at a time, either to calmer actuators (R scaled up, the tracking
   weights kept) or part of the way back to the default weights (:func:`toward_default`),
   until the set tracks the EGR rate at least as well as the default weights, or no region
   is left to move.

:func:`polish_set` runs them for a whole set, steps 1-2 in rounds: each round polishes
about the last round's result (on the transfer benchmark's seed 0 the second round lifted the
median gap closed on the higher-fidelity plant from 0.80 to 0.86; a third gave 0.84).

:func:`~mpctune.tuning.entry.repair_entries` is a further step a caller may run
between 2 and 3; :func:`polish_set` does not: it checks each region's take-over from every
other grid point instead of the drive cycle, and on the transfer benchmark's seed 1 it left
the final figures where the fallback alone leaves them (README, "What to expect on each
plant").

The learned cost was trained on design-model responses; measured over the transfer
benchmark's robust set it ranks the higher-fidelity plant's responses about their tuned
weights well enough to close most of the remaining gap there (README, "What to expect on each
plant").
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.mpc import OffsetFree, Weights
from mpctune.plant import default_regions
from mpctune.plant.plantset import PlantSet, PlantSpec
from mpctune.tuning.cones import symmetrise
from mpctune.tuning.knobs import N_KNOBS, TrustRegion, apply_knobs, calmer
from mpctune.tuning.objectives import ResponseObjective

FloatArray = NDArray[np.float64]

#: Largest factor a polish may move any weight by.
POLISH_FACTOR = 3.0
#: Largest relative growth of the drive cycle's boost or EGR-rate RMS error a polish may cause.
CYCLE_TOLERANCE = 0.05
#: The powers s of :func:`toward_default` a fallback steps a region through, in order.
FALLBACK_POWERS = (0.5, 0.25, 0.0)
#: The factors on R (every actuator calmer) a fallback steps a region through, in order.
FALLBACK_CALM = (1.5, 2.25, 3.375)


def target_plant(plants: PlantSet | None) -> PlantSpec | None:
    """The plant of a set a polish is for: its first higher-fidelity (``wahlstrom``) plant, or
    None (a set of design models only, or no set)."""
    if plants is None:
        return None
    return next((p for p in plants.plants if p.base == "wahlstrom"), None)


@dataclass(frozen=True)
class Candidate:
    """One knob setting of a polish: log factors about the tuned weights, the weights, and
    the polish objective's cost."""

    knobs: tuple[float, ...]
    weights: Weights
    cost: float


@dataclass(frozen=True)
class Polish:
    """The polish of one region.

    Attributes
    ----------
    region_index : int
    tuned : Weights
        The search's result, polished about.
    cost_before : float
        Its polish objective (target-plant cost plus the guard).
    candidates : tuple of Candidate
        The lowest-cost settings that beat ``cost_before`` (at most ``keep``), best first;
        empty when none did.
    evaluations : int
        Settings scored (each on every plant of the set).
    """

    region_index: int
    tuned: Weights
    cost_before: float
    candidates: tuple[Candidate, ...]
    evaluations: int

    @property
    def moved(self) -> bool:
        """Whether any setting beat the tuned weights."""
        return bool(self.candidates)

    @property
    def gain(self) -> float:
        """Objective decrease of the best setting (0 when none beat the tuned weights)."""
        return self.cost_before - self.candidates[0].cost if self.candidates else 0.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the weights are the controller set's)."""
        return {
            "region": self.region_index,
            "cost_before": self.cost_before,
            "candidates": [{"knobs": list(c.knobs), "cost": c.cost} for c in self.candidates],
            "evaluations": self.evaluations,
        }

    def to_json(self) -> dict[str, Any]:
        """The whole polish, JSON-ready: :meth:`to_dict` plus the tuned weights
        (:meth:`from_json` rebuilds it exactly)."""
        return {**self.to_dict(), "tuned": self.tuned.to_dict()}

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Polish:
        """Inverse of :meth:`to_json` (each candidate's weights follow from its knobs)."""
        tuned = Weights.from_dict(data["tuned"])
        candidates = []
        for c in data["candidates"]:
            knobs = tuple(float(x) for x in c["knobs"])
            candidates.append(
                Candidate(knobs, apply_knobs(tuned, np.array(knobs)), float(c["cost"]))
            )
        return cls(
            region_index=int(data["region"]),
            tuned=tuned,
            cost_before=float(data["cost_before"]),
            candidates=tuple(candidates),
            evaluations=int(data["evaluations"]),
        )


def polish_region(
    region: Any,
    objective: ResponseObjective,
    weights: Weights,
    *,
    target: PlantSpec,
    n: int = 128,
    factor: float = POLISH_FACTOR,
    keep: int = 4,
    seed: int = 0,
) -> Polish:
    """Polish one region's tuned ``weights`` on ``target`` (step 1 of the module docstring).

    Parameters
    ----------
    region : Region
    objective : LearnedCost or FeatureCost
        Scores responses; its plant set (``objective.plant_set``, which must contain
        ``target``) supplies the guard's plants.
    weights : Weights
        The search's result.
    target : PlantSpec
        The plant polished on (:func:`target_plant`).
    n : int
        Knob settings of the first round (≥ 2); the second has ``n // 2``.
    factor : float
        Trust region: no weight moves by more than this factor.
    keep : int
        Settings kept for the drive-cycle check (≥ 1), best first.
    seed : int
        Random stream (with the region index).

    Returns
    -------
    Polish
    """
    plants = objective.plant_set
    if target.name not in plants.names:
        raise InvalidInputError(f"polish target {target.name!r} is not in the plant set")
    if n < 2 or keep < 1:
        raise InvalidInputError(f"polish: need n ≥ 2 and keep ≥ 1, got n={n}, keep={keep}")
    box = TrustRegion(factor)
    score = _polish_score(objective, region, plants, plants.names.index(target.name))
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(int(region.index), 99)))
    before = float(score([weights])[0])
    tried: list[tuple[float, FloatArray]] = []
    for local in (False, True):
        if local:  # about the best so far, a third of the box's radius
            centre = min(tried, key=lambda t: t[0])[1]
            step = box.radius / 3 * (2 * rng.random((n // 2, N_KNOBS)) - 1)
            settings = np.clip(centre + step, -box.radius, box.radius)
        else:
            settings = box.candidates(rng, n, np.zeros(N_KNOBS))
        costs = score([apply_knobs(weights, a) for a in settings])
        tried += [(float(c), a) for c, a in zip(costs, settings, strict=True)]
    better = sorted((t for t in tried if t[0] < before), key=lambda t: t[0])[:keep]
    return Polish(
        region_index=int(region.index),
        tuned=weights,
        cost_before=before,
        candidates=tuple(
            Candidate(tuple(float(x) for x in a), apply_knobs(weights, a), c) for c, a in better
        ),
        evaluations=1 + len(tried),
    )


def _polish_score(
    objective: ResponseObjective, region: Any, plants: PlantSet, target: int
) -> Callable[[Sequence[Weights]], FloatArray]:
    baseline = objective.baseline_costs(region)

    def score(candidates: Sequence[Weights]) -> FloatArray:
        scored = [objective.scored_on(p, region, candidates) for p in plants.plants]
        costs = np.vstack([c for c, _ in scored])
        failed = np.any(np.vstack([hard for _, hard in scored]), axis=0)
        out = costs[target] + np.maximum(costs - baseline[:, None], 0.0).sum(axis=0)
        return np.asarray(np.where(failed, np.maximum(out, objective.failure_cost), out))

    return score


def _cycle_on(
    plant: PlantSpec, offset_free: OffsetFree | None, profile: Any
) -> Callable[[Mapping[int, Weights]], Any]:
    """The drive cycle on ``plant`` as a function of a set (regions not given run the
    default weights)."""
    from mpctune.sim import cycle_run

    options: dict[str, Any] = {"plant": plant, "profile": profile}
    if offset_free is not None:
        options["offset_free"] = offset_free
    indices = [int(r.index) for r in default_regions().regions]

    def run(weights: Mapping[int, Weights]) -> Any:
        return cycle_run({i: weights.get(i, Weights.default()) for i in indices}, **options)

    return run


def _cycle_shares(
    plant: PlantSpec, offset_free: OffsetFree | None, profile: Any, weights: Mapping[int, Weights]
) -> tuple[FloatArray, FloatArray]:
    """The drive cycle's (boost, EGR-rate) RMS errors of a set, and its squared EGR-rate
    error summed by active region (module-level, so that a process pool can run it)."""
    c = _cycle_on(plant, offset_free, profile)(weights)
    e = (c.y[:, 1] - c.reference[:, 1]) ** 2
    n_regions = len(default_regions().regions)
    by_region = np.bincount(c.region_index, weights=e, minlength=n_regions).astype(np.float64)
    t = c.tracking
    return np.array([t.boost_rms_kpa, t.egr_rms], dtype=np.float64), by_region


def _cycle_errors(
    plant: PlantSpec, offset_free: OffsetFree | None, profile: Any, weights: Mapping[int, Weights]
) -> FloatArray:
    """The drive cycle's (boost, EGR-rate) RMS errors of a set, floored at 1e-12
    (module-level, as :func:`_cycle_shares`)."""
    return np.maximum(_cycle_shares(plant, offset_free, profile, weights)[0], 1e-12)


def _check_tolerance(tolerance: float) -> None:
    if not (math.isfinite(tolerance) and tolerance >= 0.0):
        raise InvalidInputError(f"cycle tolerance must be ≥ 0, got {tolerance}")


def _record(check: Any) -> dict[str, Any]:
    """JSON-ready form of a drive-cycle check: its fields, ``region_index`` as ``region``."""
    fields = asdict(check)
    return {"region": fields.pop("region_index"), **fields}


@dataclass(frozen=True)
class CycleCheck:
    """One candidate of a region's polish put to the drive cycle on the target plant.

    ``boost_ratio`` and ``egr_ratio``: the cycle's RMS tracking errors with this candidate
    (and the polishes kept before it) over those of the unpolished set; ``kept`` when
    :func:`cycle_guard` took it.
    """

    region_index: int
    candidate: int
    boost_ratio: float
    egr_ratio: float
    kept: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return _record(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CycleCheck:
        """Inverse of :meth:`to_dict`."""
        fields = dict(data)
        return cls(region_index=int(fields.pop("region")), **fields)


def cycle_guard(
    tuned: Mapping[int, Weights],
    polishes: Sequence[Polish],
    *,
    plant: PlantSpec,
    tolerance: float = CYCLE_TOLERANCE,
    offset_free: OffsetFree | None = None,
    profile: Any = None,
    map_cycles: Callable[..., Any] = map,
    width: int = 1,
) -> tuple[dict[int, Weights], list[CycleCheck]]:
    """Keep the polishes the drive cycle on ``plant`` accepts (step 2 of the module docstring).

    Regions are taken largest gain first, and a region's candidates best first; the first
    candidate that passes is kept and the region is done.  A second pass retries the regions
    left (a polish kept late may have made room).  A candidate passes when, on the cycle
    with it and the polishes kept before it:

    - the boost and the EGR-rate RMS errors are each within ``1 + tolerance`` of the
      unpolished set's, and
    - the EGR-rate RMS error is no larger than the default weights' or, if the set is
      already above the default's, than before the candidate — the rule a validation
      applies before deployment (:mod:`mpctune.jobs.verdict`), so a polish never makes a
      set unfit nor an unfit one worse.

    Parameters
    ----------
    tuned : mapping region index → Weights
        The unpolished set (regions not given run the default weights in the cycle).
    polishes : sequence of Polish
    plant : PlantSpec
        The target plant.
    tolerance : float
        Largest relative growth of either RMS error over the unpolished set.
    offset_free : OffsetFree, optional
        The controller option of the set.
    profile : DriveProfile, optional
        Default the EUDC.
    map_cycles : callable
        Runs drive cycles (e.g. a process pool's ``map``).
    width : int
        Candidates of a region put to the cycle at once (≥ 1; the pool's size): the first
        of them that passes is kept, as if they had been tried one by one, so the result
        and the checks are the same for every width.

    Returns
    -------
    (dict, list of CycleCheck)
        The weights by region with the kept polishes, and one check per candidate tried.
    """
    _check_tolerance(tolerance)
    if width < 1:
        raise InvalidInputError(f"cycle guard: need width ≥ 1, got {width}")

    def errors(weights: Mapping[int, Weights]) -> FloatArray:
        return _cycle_errors(plant, offset_free, profile, weights)

    def trials(sets: list[dict[int, Weights]]) -> list[FloatArray]:
        n = len(sets)
        return list(map_cycles(_cycle_errors, [plant] * n, [offset_free] * n, [profile] * n, sets))

    current = dict(tuned)
    moved = sorted((p for p in polishes if p.moved), key=lambda p: (-p.gain, p.region_index))
    if not moved:
        return current, []
    base = now = errors(current)
    egr_default = errors({})[1]

    def tried(p: Polish) -> Iterator[tuple[int, dict[int, Weights], FloatArray]]:
        """A region's candidates with the kept polishes, and their cycle errors, ``width``
        at a time (lazily: a chunk runs only when the one before it had no pass)."""
        for start in range(0, len(p.candidates), width):
            sets = [
                {**current, p.region_index: c.weights} for c in p.candidates[start : start + width]
            ]
            yield from zip(itertools.count(start), sets, trials(sets))

    checks: list[CycleCheck] = []
    for _ in range(2):  # a second pass retries the regions refused before a later one helped
        before = len(checks)
        for p in moved:
            if current[p.region_index] is not tuned[p.region_index]:
                continue  # kept already
            for k, trial, after in tried(p):
                kept = bool(
                    np.all(after <= (1.0 + tolerance) * base)
                    and after[1] <= max(egr_default, now[1])
                )
                ratio = after / base
                checks.append(CycleCheck(p.region_index, k, float(ratio[0]), float(ratio[1]), kept))
                if kept:
                    current, now = trial, after
                    break
        if not any(c.kept for c in checks[before:]):
            break
    return current, checks


def toward_default(weights: Weights, s: float) -> Weights:
    """``weights`` moved toward the default P = Q = I, R = I: each matrix W becomes W^s.

    This is the geodesic from the default to the weights in the log-Euclidean metric
    (log W^s = s·log W): ``s = 1`` gives the weights, ``s = 0`` the default, and in between
    every eigenvalue λ moves to λ^s, so that a ratio of weights shrinks by the same power
    whatever its scale (R's floor 0.01 becomes 0.1 at s = 1/2).  Semidefinite P and Q stay
    semidefinite (a zero eigenvalue stays zero for s > 0).
    """
    if not (math.isfinite(s) and 0.0 <= s <= 1.0):
        raise InvalidInputError(f"toward_default: need 0 ≤ s ≤ 1, got {s}")
    if s == 0.0:
        return Weights.default()

    def power(m: FloatArray) -> FloatArray:
        lam, v = np.linalg.eigh(m)
        return symmetrise((v * np.maximum(lam, 0.0) ** s) @ v.T)

    return Weights(power(weights.P), power(weights.Q), power(weights.R))


@dataclass(frozen=True)
class FallbackCheck:
    """One step of :func:`cycle_fallback`: region ``region_index`` at ``toward_default(·,
    power)`` of its weights with R scaled by ``calm``, with the drive cycle's boost and
    EGR-rate RMS errors over the default weights' (the steps kept before it in), ``kept``
    when taken."""

    region_index: int
    power: float
    boost_ratio: float
    egr_ratio: float
    kept: bool
    calm: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return _record(self)


def cycle_fallback(
    weights: Mapping[int, Weights],
    *,
    plant: PlantSpec,
    region_cost: Callable[[int, Weights], float],
    tolerance: float = CYCLE_TOLERANCE,
    powers: Sequence[float] = FALLBACK_POWERS,
    calm: Sequence[float] = FALLBACK_CALM,
    candidates: int = 4,
    offset_free: OffsetFree | None = None,
    profile: Any = None,
    map_cycles: Callable[..., Any] = map,
) -> tuple[dict[int, Weights], list[FallbackCheck]]:
    """Move regions toward calmer or default weights until the drive cycle on ``plant``
    tracks the EGR rate at least as well as the default weights (step 3 of the module
    docstring).

    Nothing moves when the set already does.  Otherwise, step by step: the ``candidates``
    regions with the largest excess squared EGR-rate error over the default weights' (summed
    over the samples where each is the active region) are each tried one rung further on
    either of two ladders — the next power of ``powers`` (``toward_default(·, s)``) and the
    next factor of ``calm`` on R (every actuator calmer, the tracking weights kept); a
    region's weights are ``toward_default(original with R·c, s)`` — and the trial kept is
    the one that removes the most squared cycle error per share of the region's
    step-response gain it gives up (``region_cost``: lower is better; the gain is the
    default weights' cost minus the original's).  A trial is eligible only if it lowers the
    EGR-rate RMS error and keeps the boost RMS error within ``1 + tolerance`` of the larger
    of the set's (as given) and the default weights'.  It stops when the EGR-rate RMS error
    is at most the default weights', or when no trial is eligible.

    Parameters
    ----------
    weights : mapping region index → Weights
        The set (regions not given run the default weights in the cycle and are not moved).
    plant : PlantSpec
        The target plant.
    region_cost : callable (region index, Weights) → float
        A region's step-response cost (the polish objective).
    tolerance : float
        Largest relative growth of the boost RMS error allowed.
    powers : sequence of float
        Decreasing powers in [0, 1) each region steps through.
    calm : sequence of float
        Increasing factors > 1 on R each region steps through (empty: powers only).
    candidates : int
        Regions tried per step (≥ 1).
    offset_free : OffsetFree, optional
    profile : DriveProfile, optional
        Default the EUDC.
    map_cycles : callable
        Runs a step's trials (e.g. a process pool's ``map``; the result is the same).

    Returns
    -------
    (dict, list of FallbackCheck)
        The weights by region with the kept steps, and one check per trial.
    """
    steps = [float(s) for s in powers]
    if any(not 0.0 <= s < 1.0 for s in steps) or any(b >= a for a, b in itertools.pairwise(steps)):
        raise InvalidInputError(f"fallback powers must decrease within [0, 1), got {steps}")
    factors = [float(c) for c in calm]
    if any(not c > 1.0 for c in factors) or any(b <= a for a, b in itertools.pairwise(factors)):
        raise InvalidInputError(f"fallback calm factors must increase above 1, got {factors}")
    _check_tolerance(tolerance)
    if candidates < 1:
        raise InvalidInputError(f"fallback: need candidates ≥ 1, got {candidates}")

    def runs(sets: list[dict[int, Weights]]) -> list[tuple[FloatArray, FloatArray]]:
        n = len(sets)
        return list(map_cycles(_cycle_shares, [plant] * n, [offset_free] * n, [profile] * n, sets))

    original, current = dict(weights), dict(weights)
    (default, default_share), (now, share) = runs([{}, current])
    checks: list[FallbackCheck] = []
    if now[1] <= default[1]:
        return current, checks
    boost_limit = (1.0 + tolerance) * max(now[0], default[0])
    target_sum = share.sum() * (default[1] / now[1]) ** 2  # squared error at the default's RMS
    cost = {i: region_cost(i, w) for i, w in original.items()}
    gain = {
        i: max(region_cost(i, Weights.default()) - cost[i], 1e-9 * max(1.0, abs(cost[i])))
        for i in original
    }
    # Each region's rung on the two ladders (−1: not moved on it).
    rung = {i: (-1, -1) for i in original}

    def at(index: int, level: int, calm_level: int) -> tuple[float, float, Weights]:
        s = 1.0 if level < 0 else steps[level]
        c = 1.0 if calm_level < 0 else factors[calm_level]
        w = original[index] if c == 1.0 else apply_knobs(original[index], calmer(c))
        return s, c, w if s == 1.0 else toward_default(w, s)

    while now[1] > default[1]:
        excess = share - default_share
        moves = []
        for index in sorted(original, key=lambda i: (-excess[i], i)):
            level, calm_level = rung[index]
            nexts = [(level + 1, calm_level)] if level + 1 < len(steps) else []
            if calm_level + 1 < len(factors) and (level < 0 or steps[level] > 0.0):
                nexts.append((level, calm_level + 1))
            if excess[index] > 0.0 and nexts:
                moves += [(index, r) for r in nexts]
            if len({i for i, _ in moves}) == candidates:
                break
        placed = [at(i, *r) for i, r in moves]
        trials = [{**current, i: w} for (i, _), (_, _, w) in zip(moves, placed, strict=True)]
        best: (
            tuple[float, int, tuple[int, int], dict[int, Weights], FloatArray, FloatArray, float]
            | None
        ) = None
        for (index, r), (s, c, moved), trial, (after, after_share) in zip(
            moves, placed, trials, runs(trials), strict=True
        ):
            ratio = after / np.maximum(default, 1e-12)
            eligible = bool(after[1] < now[1] and after[0] <= boost_limit)
            checks.append(
                FallbackCheck(
                    region_index=index, power=s, boost_ratio=float(ratio[0]),
                    egr_ratio=float(ratio[1]), kept=False, calm=c,
                )
            )  # fmt: skip
            if not eligible:
                continue
            moved_cost = region_cost(index, moved)
            lost = max(moved_cost - cost[index], 0.0) / gain[index]
            # Error removed beyond the default weights' is worth nothing more.
            removed = min(share.sum() - after_share.sum(), share.sum() - target_sum)
            worth = removed / (lost + 0.05)
            if best is None or worth > best[0]:
                best = (worth, len(checks) - 1, r, trial, after, after_share, moved_cost)
        if best is None:
            break
        _, k, r, current, now, share, moved_cost = best
        index = checks[k].region_index
        checks[k] = replace(checks[k], kept=True)
        rung[index] = r
        cost[index] = moved_cost
    return current, checks


@dataclass(frozen=True)
class PolishRound:
    """One round of :func:`polish_set`: each region's :class:`Polish` and every drive-cycle
    check."""

    polishes: tuple[Polish, ...]
    checks: tuple[CycleCheck, ...]

    @property
    def kept(self) -> list[int]:
        """Regions whose polish was kept in this round."""
        return sorted(c.region_index for c in self.checks if c.kept)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "kept": self.kept,
            "regions": [p.to_dict() for p in self.polishes],
            "cycle": [c.to_dict() for c in self.checks],
        }

    def to_json(self) -> dict[str, Any]:
        """The whole round, JSON-ready (:meth:`from_json` rebuilds it exactly)."""
        return {
            "polishes": [p.to_json() for p in self.polishes],
            "checks": [c.to_dict() for c in self.checks],
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> PolishRound:
        """Inverse of :meth:`to_json`."""
        return cls(
            tuple(Polish.from_json(p) for p in data["polishes"]),
            tuple(CycleCheck.from_dict(c) for c in data["checks"]),
        )


@dataclass(frozen=True)
class PolishedSet:
    """The outcome of :func:`polish_set`: the weights by region (the kept polishes and
    fallback steps in), its rounds and the fallback's steps."""

    weights: dict[int, Weights]
    rounds: tuple[PolishRound, ...]
    fallback: tuple[FallbackCheck, ...] = ()

    @property
    def fell_back(self) -> list[int]:
        """Regions the fallback moved toward the default weights."""
        return sorted({c.region_index for c in self.fallback if c.kept})

    @property
    def kept(self) -> list[int]:
        """Regions whose weights a round or the fallback changed."""
        return sorted({i for r in self.rounds for i in r.kept} | set(self.fell_back))

    def to_dict(self, target: PlantSpec) -> dict[str, Any]:
        """JSON-ready record (a controller set's provenance)."""
        return {
            "plant": target.name,
            "factor": POLISH_FACTOR,
            "cycle_tolerance": CYCLE_TOLERANCE,
            "kept": self.kept,
            "rounds": [r.to_dict() for r in self.rounds],
            "fell_back": self.fell_back,
            "fallback": [c.to_dict() for c in self.fallback],
        }


def polish_set(
    regions: Sequence[Any],
    objective: ResponseObjective,
    weights: Mapping[int, Weights],
    *,
    target: PlantSpec,
    n: int = 128,
    rounds: int = 2,
    seed: int = 0,
    fallback: bool = True,
    progress: Callable[[float, str], None] | None = None,
    map_regions: Callable[..., Any] = map,
    width: int = 1,
) -> PolishedSet:
    """Polish every region of a tuned set on ``target``, then :func:`cycle_guard` it; each
    further round polishes about the previous round's result (random stream ``seed + round``;
    its cycle check measures against the previous round's set).  Last (unless ``fallback`` is
    False), :func:`fall_back` moves regions toward the default weights if the set still
    tracks the drive cycle's EGR rate worse than they do.

    ``map_regions`` runs the per-region polishes and the cycle checks (e.g. a process pool's
    ``map``; the objective must then be picklable), ``width`` of a region's candidates at
    once in the checks (:func:`cycle_guard`; give the pool's size);
    ``progress(fraction, message)`` hears of each region and of each cycle check.
    """
    if rounds < 1:
        raise InvalidInputError(f"polish: need at least one round, got {rounds}")
    current, done = dict(weights), []
    for k in range(rounds):

        def report(fraction: float, message: str, k: int = k) -> None:
            if progress is not None:
                progress((k + fraction) / rounds, f"polish round {k + 1}/{rounds}: {message}")

        polishes = []
        runs = map_regions(
            _polish_one, regions, [objective] * len(regions),
            [current[int(r.index)] for r in regions], [target] * len(regions),
            [n] * len(regions), [seed + k] * len(regions),
        )  # fmt: skip
        for i, polish in enumerate(runs):
            polishes.append(polish)
            report(0.8 * (i + 1) / len(regions), f"region {polish.region_index} polished")
        report(0.8, f"drive cycle on {target.name}: checking the polished regions")
        current, polish_round = guard_round(
            current, polishes, plant=target, offset_free=objective.offset_free,
            map_cycles=map_regions, width=width,
        )  # fmt: skip
        done.append(polish_round)
    if not fallback:
        return PolishedSet(current, tuple(done))
    if progress is not None:
        progress(1.0, f"drive cycle on {target.name}: comparing the set with the default weights")
    current, steps = fall_back(regions, objective, current, target=target)
    return PolishedSet(current, tuple(done), tuple(steps))


def guard_round(
    current: Mapping[int, Weights],
    polishes: Sequence[Polish],
    *,
    plant: PlantSpec,
    offset_free: OffsetFree | None = None,
    map_cycles: Callable[..., Any] = map,
    width: int = 1,
) -> tuple[dict[int, Weights], PolishRound]:
    """Close one round of :func:`polish_set`: :func:`cycle_guard` of the round's polishes
    about ``current`` (``map_cycles`` and ``width`` as there); the weights after it and the
    round's record.

    A caller that runs the regions' :func:`polish_region` elsewhere (a tune job runs one task
    per region) closes each round with this, then runs :func:`fall_back` after the last.
    """
    weights, checks = cycle_guard(
        current, polishes, plant=plant, offset_free=offset_free, map_cycles=map_cycles,
        width=width,
    )  # fmt: skip
    return weights, PolishRound(tuple(polishes), tuple(checks))


def fall_back(
    regions: Sequence[Any],
    objective: ResponseObjective,
    weights: Mapping[int, Weights],
    *,
    target: PlantSpec,
    powers: Sequence[float] = FALLBACK_POWERS,
    calm: Sequence[float] = FALLBACK_CALM,
    map_cycles: Callable[..., Any] = map,
) -> tuple[dict[int, Weights], list[FallbackCheck]]:
    """:func:`cycle_fallback` of a set with the polish objective on ``target`` as the
    regions' step-response cost (``regions`` holds every region of ``weights``;
    ``map_cycles`` runs the drive cycles, e.g. a process pool's ``map``)."""
    by_index = {int(r.index): r for r in regions}
    target_index = objective.plant_set.names.index(target.name)

    def region_cost(index: int, w: Weights) -> float:
        score = _polish_score(objective, by_index[index], objective.plant_set, target_index)
        return float(score([w])[0])

    return cycle_fallback(
        weights,
        plant=target,
        region_cost=region_cost,
        powers=powers,
        calm=calm,
        offset_free=objective.offset_free,
        map_cycles=map_cycles,
    )


def _polish_one(
    region: Any, objective: ResponseObjective, weights: Weights, target: PlantSpec, n: int,
    seed: int,
) -> Polish:  # fmt: skip
    return polish_region(region, objective, weights, target=target, n=n, seed=seed)
