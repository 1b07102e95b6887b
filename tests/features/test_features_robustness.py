"""Features are insensitive to small noise and continuous in the response."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mpctune.features import PAPER_8, step_features

T = np.linspace(0.0, 5.0, 251)


def second_order(t: np.ndarray, zeta: float, wn: float, delay: float = 0.0) -> np.ndarray:
    s = np.clip(t - delay, 0.0, None)
    wd = wn * np.sqrt(1.0 - zeta**2)
    phase = zeta / np.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + phase * np.sin(wd * s))


def paper8(y1: np.ndarray, y2: np.ndarray) -> np.ndarray:
    return step_features(T, np.column_stack([y1, y2]), feature_set=PAPER_8).values


def test_small_noise_changes_features_little() -> None:
    rng = np.random.default_rng(0)
    clean1, clean2 = second_order(T, 0.7, 4.0), second_order(T, 1.0 - 1e-9, 2.5)
    base = paper8(clean1, clean2)
    sigma = 0.002  # 0.2 % of the step, white, on every sample
    diffs = np.array(
        [
            np.abs(
                paper8(
                    clean1 + sigma * rng.standard_normal(T.size),
                    clean2 + sigma * rng.standard_normal(T.size),
                )
                - base
            )
            for _ in range(20)
        ]
    )
    # over/undershoot and s.s. error [%]: within the noise's extreme value over 251 samples
    # (≈ 4σ); settling times [s] within 0.2 s (the hard last exit would move by seconds).
    assert np.all(diffs[:, [0, 1, 3, 4, 5, 7]] <= 400 * sigma), diffs.max(axis=0)
    assert np.all(diffs[:, [2, 6]] <= 0.2), diffs.max(axis=0)
    assert np.all(np.median(diffs[:, [2, 6]], axis=0) <= 0.05)


def test_noise_on_a_settled_response_does_not_unsettle_it() -> None:
    rng = np.random.default_rng(7)
    y = second_order(T, 0.8, 4.0)
    ts_clean = paper8(y, y)[2]
    # 0.5 % noise: single samples leave the 1 % band now and then near the end.
    noisy = y + 0.005 * rng.standard_normal(T.size)
    assert np.sum(np.abs(noisy[T > 3.0] - 1.0) > 0.01) >= 2
    f = step_features(T, np.column_stack([noisy, y]), feature_set=PAPER_8)
    assert abs(f.values[2] - ts_clean) < 0.2
    assert f.failure is None


def settling(zeta: float) -> float:
    y = second_order(T, zeta, 4.0)
    return float(paper8(y, y)[2])


def hard_settling(zeta: float) -> float:
    y = second_order(T, zeta, 4.0)
    return float(T[np.flatnonzero(np.abs(y - 1.0) > 0.01)[-1]])


def largest_step(f: Callable[[float], float], grid: np.ndarray) -> tuple[float, int]:
    values = np.array([f(z) for z in grid])
    k = int(np.argmax(np.abs(np.diff(values))))
    return float(abs(values[k + 1] - values[k])), k


def test_settling_time_is_continuous_in_damping() -> None:
    # The standard (hard) last-exit time jumps by about half a period whenever a lobe peak
    # crosses the band, however finely ζ is resolved; ours is Lipschitz: refining the step
    # of ζ tenfold shrinks its largest change about tenfold.
    grid = np.linspace(0.25, 0.9, 651)
    for f, continuous in ((settling, True), (hard_settling, False)):
        step, k = largest_step(f, grid)
        fine_step, _ = largest_step(f, np.linspace(grid[k], grid[k + 1], 11))
        if continuous:
            assert fine_step < 0.2 * step
        else:
            assert step > 0.2 and fine_step > 0.9 * step


def test_overshoot_is_continuous_in_damping() -> None:
    zetas = np.linspace(0.25, 0.9, 651)
    overshoot = np.array(
        [paper8(second_order(T, z, 4.0), second_order(T, z, 4.0))[1] for z in zetas]
    )
    assert np.max(np.abs(np.diff(overshoot))) < 0.2  # % per Δζ = 0.001


def test_features_are_continuous_in_a_time_shift() -> None:
    delays = np.linspace(0.0, 0.1, 101)  # sub-sample shifts of the 20 ms grid
    F = np.array(
        [paper8(second_order(T, 0.5, 4.0, d), second_order(T, 0.7, 3.0, d)) for d in delays]
    )
    steps = np.abs(np.diff(F, axis=0))
    assert np.max(steps[:, [2, 6]]) < 0.01  # settling moves by ≈ the 1 ms shift
    assert np.max(steps[:, [1, 5]]) < 0.05
