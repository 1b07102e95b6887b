"""Candidates of a round: the tuned result, the search path and local moves around it."""

from __future__ import annotations

import numpy as np
import pytest

from mpctune.campaign import RegionCandidates, path_weights
from mpctune.campaign.candidates import LOCAL_STEPS
from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights
from mpctune.tuning import DEFAULT, ObjectiveProvenance, TuningRun
from mpctune.tuning.region import RegionTuning, RestartResult, Start


def _w(p: float, r: float) -> Weights:
    return Weights(np.diag([p, 1.0, 2.0, 0.5]), np.eye(4), np.diag([r, 1.0, 0.3]))


def _run() -> TuningRun:
    prov = ObjectiveProvenance(kind="given", name="test", plant="airpath4", feature_set="x v1")
    best, other = _w(3.0, 0.5), _w(0.2, 4.0)
    restarts = (
        RestartResult(0, 0, "nesterov", Start(0, _w(1.0, 1.0), 5.0), best, 1.0, (1.0,), 10),
        RestartResult(0, 1, "nesterov", Start(1, _w(2.0, 2.0), 6.0), other, 2.0, (2.0,), 10),
    )
    region = RegionTuning(
        region_index=0,
        theta=(1000.0, 50.0),
        weights=best,
        cost=1.0,
        default_cost=7.0,
        initial_best_cost=5.0,
        restarts=restarts,
        evaluations=21,
        preset=DEFAULT,
        seed=0,
        provenance=prov,
    )
    return TuningRun((region,), DEFAULT, 0, prov)


def test_path_weights_are_tuned_then_search_path_then_local_moves() -> None:
    plan = path_weights(_run(), np.random.default_rng(0), n_local=4)
    weights, sources = plan[0]
    assert sources == ["tuned", "start", "restart", "start", "local", "local", "local", "local"]
    assert weights[0] == _w(3.0, 0.5)
    assert weights[1] == _w(1.0, 1.0) and weights[2] == _w(0.2, 4.0)
    space = DEFAULT.space()
    x0 = space.to_vector(space.to_params((weights[0].P, weights[0].Q, weights[0].R)))
    for j, w in enumerate(weights[4:]):
        x = space.to_vector(space.to_params((w.P, w.Q, w.R)))
        # The move's length in log coordinates (no bound is near these weights).
        assert np.linalg.norm(x - x0) == pytest.approx(LOCAL_STEPS[j % 2], rel=1e-6)
        assert np.all(np.linalg.eigvalsh(w.R) >= 1e-2 - 1e-12)


def test_region_candidates_check_their_arrays() -> None:
    with pytest.raises(InvalidInputError):
        RegionCandidates(0, (), np.zeros((0, 3)), (), np.zeros(0), np.zeros(0))
    with pytest.raises(InvalidInputError):
        RegionCandidates(0, (_w(1, 1),), np.zeros((2, 3)), ("tuned",), np.zeros(1), np.zeros(1))


def test_safe_candidates_drop_what_the_plant_set_scores_worse_than_the_tuned_result() -> None:
    from mpctune.campaign import safe_candidates

    weights = tuple(_w(p, 1.0) for p in (1.0, 2.0, 3.0, 4.0))
    cands = RegionCandidates(
        0, weights, np.arange(8.0).reshape(4, 2), ("tuned", "start", "local", "local"),
        np.array([6.0, 5.0, 7.0, 4.0]), np.zeros(4),
    )  # fmt: skip
    seen: list[object] = []

    def objective(region: object, ws: list[Weights]) -> np.ndarray:
        seen.append(region)
        assert tuple(ws) == weights
        return np.array([2.0, 2.4, 9.0, 1.0])  # the third fails on another plant

    safe = safe_candidates(cands, "region", objective, tolerance=0.5)
    assert seen == ["region"]
    assert safe.weights == (weights[0], weights[1], weights[3])
    assert safe.sources == ("tuned", "start", "local")
    np.testing.assert_array_equal(safe.mean, [6.0, 5.0, 4.0])
    np.testing.assert_array_equal(safe.features, cands.features[[0, 1, 3]])
    # The tuned result stays even when the objective ranks it worst.
    kept = safe_candidates(cands, "region", lambda r, ws: np.array([9.0, 1.0, 1.0, 1.0]))
    assert kept.sources[0] == "tuned"
    with pytest.raises(InvalidInputError):
        cands.subset([False] * 4)
