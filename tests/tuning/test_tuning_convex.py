"""The Nesterov–Spokoiny method and the baselines on convex problems over PSD matrices."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pytest

from mpctune.tuning import (
    CMAES,
    DEFAULT,
    PAPER,
    MatrixSpace,
    Point,
    cma_es,
    haar_orthogonal,
    nesterov_spokoiny,
    project_spectrum,
)

D_FLOOR = 0.1


def _rotated(n: int, eigenvalues: list[float], rng: np.random.Generator) -> np.ndarray:
    U = haar_orthogonal(n, rng)
    return U @ np.diag(eigenvalues) @ U.T


@pytest.fixture(scope="module")
def targets() -> Point:
    # Targets with zero and negative eigenvalues: the minimiser of ‖W − A‖² over the cones
    # is the projection of A (rank-deficient P, Q on the cone's boundary, R on its floor).
    rng = np.random.default_rng(0)
    return (
        _rotated(4, [2.0, 1.0, 0.0, -0.2], rng),
        _rotated(4, [3.0, 0.5, 0.0, 0.0], rng),
        _rotated(3, [1.0, 0.5, 0.05], rng),
    )


def _distance_cost(targets: Point):  # type: ignore[no-untyped-def]
    def cost(points: Sequence[Point]) -> np.ndarray:
        return np.array(
            [
                sum(float(np.sum((W - A) ** 2)) for W, A in zip(p, targets, strict=True))
                for p in points
            ]
        )

    return cost


def _minimiser(targets: Point, space: MatrixSpace) -> Point:
    return tuple(
        project_spectrum(A, b.lower, b.upper) for A, b in zip(targets, space.blocks, strict=True)
    )


def _distance(a: Point, b: Point) -> float:
    return float(np.sqrt(sum(np.sum((x - y) ** 2) for x, y in zip(a, b, strict=True))))


START: Point = (np.eye(4), np.eye(4), np.eye(3))


def test_paper_method_converges_to_the_known_minimiser(targets: Point) -> None:
    # The paper's algorithm (forward oracle, one direction, matrix coordinates) with the
    # smooth-convex step 1/(4(n + 4)L) of Nesterov–Spokoiny, n = 26, L = 2.
    preset = PAPER.with_overrides(
        mu=1e-6, step0=1 / (4 * 30 * 2), step_decay="constant", iterations=1500, d=D_FLOOR
    )
    x_star = _minimiser(targets, preset.space())
    trace = nesterov_spokoiny(_distance_cost(targets), START, preset, np.random.default_rng(1))
    assert _distance(START, x_star) > 3.0
    assert _distance(trace.best, x_star) < 0.1
    assert trace.evaluations == 2 * 1500 + 1
    assert list(trace.history) == sorted(trace.history, reverse=True)
    P, Q, R = trace.best
    assert np.linalg.eigvalsh(P).min() >= 0.0 and np.linalg.eigvalsh(Q).min() >= 0.0
    assert np.linalg.eigvalsh(R).min() >= D_FLOOR


def test_default_settings_converge_in_matrix_coordinates(targets: Point) -> None:
    preset = DEFAULT.with_overrides(coordinates="matrix", iterations=300, d=D_FLOOR)
    x_star = _minimiser(targets, preset.space())
    trace = nesterov_spokoiny(_distance_cost(targets), START, preset, np.random.default_rng(2))
    assert _distance(trace.best, x_star) < 0.15
    assert trace.evaluations == 300 * preset.evaluations_per_iteration + 1


def test_cma_es_baseline_converges(targets: Point) -> None:
    preset = CMAES.with_overrides(coordinates="matrix", iterations=150, d=D_FLOOR, sigma0=0.5)
    x_star = _minimiser(targets, preset.space())
    cost = _distance_cost(targets)
    trace = cma_es(cost, START, preset, np.random.default_rng(3), start_cost=cost([START])[0])
    assert _distance(trace.best, x_star) < 0.3
    assert trace.evaluations == 150 * preset.directions


def test_same_seed_same_trace(targets: Point) -> None:
    preset = DEFAULT.with_overrides(iterations=10)
    cost = _distance_cost(targets)
    a = nesterov_spokoiny(cost, START, preset, np.random.default_rng(9))
    b = nesterov_spokoiny(cost, START, preset, np.random.default_rng(9))
    assert a.history == b.history
    assert all(np.array_equal(x, y) for x, y in zip(a.best, b.best, strict=True))


def test_paper_constants_barely_move() -> None:
    # With μ = 1e-9 and h_j = 1e-6/√(j+1) on an O(1) cost the iterate moves by ~1e-6: the
    # paper's result is in effect its best initial point (which is why a default exists).
    target = (2.0 * np.eye(4), 2.0 * np.eye(4), 2.0 * np.eye(3))
    trace = nesterov_spokoiny(_distance_cost(target), START, PAPER, np.random.default_rng(0))
    assert trace.start_cost - trace.best_cost < 1e-3
    assert trace.evaluations == 2 * 50 + 1
