"""Nesterov–Spokoiny random gradient-free search over tuples of symmetric matrices.

The method of the paper's App. C (after Nesterov & Spokoiny, "Random gradient-free
minimization of convex functions", Sec. 4): at iterate ``X_j`` draw random symmetric
directions ``M`` (:mod:`mpctune.tuning.directions`), form the random oracle

    g_μ(X_j) = (f(X_j + μM) − f(X_j))/μ · M        (forward, the paper)
    g_μ(X_j) = (f(X_j + μM) − f(X_j − μM))/(2μ) · M  (central)

averaged over the directions of one iteration, and step ``X_{j+1} = π(X_j − h_j B⁻¹ g_μ)``
with ``π`` the projection onto the feasible spectral set and ``B = I`` (the coordinates are
already scaled: the MPC works in normalised deviation units, and in log coordinates every
weight moves relatively).  Probe points are mapped into the feasible set before evaluation
so the objective never sees an infeasible matrix.  The best evaluated iterate is returned.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.tuning.directions import random_block_direction
from mpctune.tuning.presets import Preset
from mpctune.tuning.space import MatrixSpace, Point

FloatArray = NDArray[np.float64]
BatchCost = Callable[[Sequence[Point]], FloatArray]
"""Costs of a batch of points (matrices in the weights' space), shape (n,)."""
IterationCallback = Callable[[int, float], None]
"""Called after every iteration with (iteration index, best cost so far)."""

# Cost difference assumed for a probe that scored non-finite (a failed closed loop).
_SLOPE_CAP = 1e3


@dataclass(frozen=True)
class SearchTrace:
    """Outcome of one optimisation run from one initial point.

    Attributes
    ----------
    best : tuple of ndarray
        Lowest-cost point evaluated (matrices, feasible).
    best_cost : float
        Its cost.
    start_cost : float
        Cost of the initial point.
    history : tuple of float
        Best cost after each iteration, length ``iterations``.
    evaluations : int
        Objective evaluations used.
    """

    best: Point
    best_cost: float
    start_cost: float
    history: tuple[float, ...]
    evaluations: int


class _BestTracker:
    """Keeps the lowest-cost point seen and counts evaluations."""

    def __init__(self, point: Point, cost: float) -> None:
        self.point, self.cost, self.evaluations = point, cost, 0
        self.history: list[float] = []

    def offer(self, points: Sequence[Point], costs: FloatArray) -> None:
        self.evaluations += len(points)
        i = int(np.argmin(costs))
        if costs[i] < self.cost:
            self.point, self.cost = points[i], float(costs[i])


def evaluate(cost: BatchCost, points: Sequence[Point]) -> FloatArray:
    """Evaluate a batch and check the objective kept its contract (one finite cost each)."""
    values = np.asarray(cost(points), dtype=np.float64)
    if values.shape != (len(points),):
        raise InvalidInputError(f"objective returned shape {values.shape} for {len(points)}")
    # NaN would poison argmin and the oracle: an objective must score failures, not NaN them.
    return np.where(np.isfinite(values), values, np.inf)


def nesterov_spokoiny(
    cost: BatchCost,
    start: Point,
    preset: Preset,
    rng: np.random.Generator,
    *,
    start_cost: float | None = None,
    on_iteration: IterationCallback | None = None,
) -> SearchTrace:
    """Minimise ``cost`` from ``start`` by projected random gradient-free search.

    Parameters
    ----------
    cost : callable
        Batch objective over points of ``preset.space()``.
    start : tuple of ndarray
        Initial point ``(P_0, Q_0, R_0)`` (any feasible matrices).
    preset : Preset
        ``iterations``, ``mu``, ``step0``, ``step_rule``, ``difference``, ``directions``
        and the coordinates are used.
    rng : numpy.random.Generator
        Source of the random directions.
    start_cost : float, optional
        Known cost of ``start`` (saves one evaluation at the first iteration).
    on_iteration : callable, optional
        Progress callback ``(iteration, best_cost)``.

    Returns
    -------
    SearchTrace
        The best iterate and the cost history.
    """
    space = preset.space()
    X = space.to_params(start)
    x_weights = space.to_weights(X)
    evaluations = 0
    if start_cost is None:
        start_cost = float(evaluate(cost, [x_weights])[0])
        evaluations = 1
    tracker = _BestTracker(x_weights, start_cost)
    tracker.evaluations = evaluations
    f_x: float | None = start_cost
    for j in range(preset.iterations):
        X = _iteration(cost, space, preset, X, f_x, j, rng, tracker)
        f_x = None  # the new iterate is evaluated with the next batch
        if on_iteration is not None:
            on_iteration(j, tracker.cost)
    if preset.iterations > 0:
        x_weights = space.to_weights(X)
        tracker.offer([x_weights], evaluate(cost, [x_weights]))
        tracker.history[-1] = tracker.cost
    return SearchTrace(
        best=tracker.point,
        best_cost=tracker.cost,
        start_cost=start_cost,
        history=tuple(tracker.history),
        evaluations=tracker.evaluations,
    )


def _iteration(
    cost: BatchCost,
    space: MatrixSpace,
    preset: Preset,
    X: Point,
    f_x: float | None,
    j: int,
    rng: np.random.Generator,
    tracker: _BestTracker,
) -> Point:
    """One oracle evaluation (as one batch) and projected step; returns ``X_{j+1}``."""
    dirs = [random_block_direction(space.sizes, rng) for _ in range(preset.directions)]
    probes = [_shift(X, M, preset.mu) for M in dirs]
    if preset.difference == "central":
        probes += [_shift(X, M, -preset.mu) for M in dirs]
    batch = [space.to_weights(p) for p in probes]
    if f_x is None:
        batch.insert(0, space.to_weights(X))
    costs = evaluate(cost, batch)
    tracker.offer(batch, costs)
    tracker.history.append(tracker.cost)
    if f_x is None:
        f_x, costs = float(costs[0]), costs[1:]
    g = _oracle(dirs, costs, f_x, preset)
    return space.project(_shift(X, g, -_step(preset, j, g)))


def _oracle(dirs: Sequence[Point], costs: FloatArray, f_x: float, preset: Preset) -> Point:
    k = len(dirs)
    if preset.difference == "central":
        slopes = (costs[:k] - costs[k:]) / (2.0 * preset.mu)
    else:
        slopes = (costs[:k] - f_x) / preset.mu
    # A probe that failed (inf) says "not this way" but has no finite slope: cap it.
    slopes = np.nan_to_num(
        slopes, nan=0.0, posinf=_SLOPE_CAP / preset.mu, neginf=-_SLOPE_CAP / preset.mu
    )
    return tuple(
        sum((s * M[b] for s, M in zip(slopes, dirs, strict=True)), np.zeros_like(dirs[0][b])) / k
        for b in range(len(dirs[0]))
    )


def _step(preset: Preset, j: int, g: Point) -> float:
    h = preset.step0 / math.sqrt(j + 1.0) if preset.step_decay == "sqrt" else preset.step0
    if preset.step_rule == "plain":
        return h
    norm = math.sqrt(sum(float(np.sum(G * G)) for G in g))
    return h / norm if norm > 0.0 else 0.0


def _shift(X: Point, M: Point, t: float) -> Point:
    return tuple(Xb + t * Mb for Xb, Mb in zip(X, M, strict=True))
