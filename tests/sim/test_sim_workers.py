"""When ``step_responses`` fans out to worker processes (``MIN_PER_WORKER``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import mpctune.sim.step as step
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.sim import step_responses


def _weights(n: int) -> list[Weights]:
    return [Weights(np.eye(4), np.eye(4), s * np.eye(3)) for s in np.geomspace(0.01, 3.0, n)]


class _NoPool:
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        raise AssertionError("a small batch must not start worker processes")


def test_a_tuner_sized_batch_stays_in_process(monkeypatch: pytest.MonkeyPatch) -> None:
    # 402 responses: a default-preset initial batch twice over; spawning would cost ~10 s.
    monkeypatch.setattr(step, "ProcessPoolExecutor", _NoPool)
    assert 2 * step.MIN_PER_WORKER > 402
    out = step_responses(default_regions()[2], _weights(402), n_jobs=2)
    assert len(out) == 402


def test_workers_give_the_in_process_result(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(step, "MIN_PER_WORKER", 8)
    ws = _weights(16)
    serial = step_responses(default_regions()[2], ws)
    parallel = step_responses(default_regions()[2], ws, n_jobs=2)
    for a, b in zip(serial, parallel, strict=True):
        assert np.array_equal(a.y, b.y) and np.array_equal(a.u, b.u)
