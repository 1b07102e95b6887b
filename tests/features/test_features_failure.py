"""Failed responses are flagged and their features score badly."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from mpctune.features import EXTENDED, step_features

T = np.linspace(0.0, 5.0, 251)
U_MID = np.tile([60.0, 40.0, 50.0], (T.size, 1))
CEILING = 5.0 + EXTENDED.params.failure_penalty  # window + penalty [s]


def good() -> np.ndarray:
    return 1.0 - np.exp(-T / 0.3)


def run(y1: np.ndarray, y2: np.ndarray | None = None, u: np.ndarray = U_MID):
    return step_features(T, np.column_stack([y1, good() if y2 is None else y2]), u=u)


def test_good_response_has_no_failure() -> None:
    assert run(good()).failure is None


def test_slow_response_is_not_settled_and_penalised() -> None:
    f = run(1.0 - np.exp(-T / 3.0))
    assert f.failure is not None
    assert f.failure.not_settled == (True, False)
    assert f.failure.flags == ("y1:not_settled",)
    assert_allclose(f["y1_settling_time"], CEILING, atol=1e-9)
    assert f["y2_settling_time"] < 2.0


def test_not_settled_penalty_is_continuous() -> None:
    # Responses whose settling time moves through the tail get a continuous penalty.
    taus = np.linspace(0.9, 1.6, 141)
    ts = np.array([run(1.0 - np.exp(-T / tau))["y1_settling_time"] for tau in taus])
    assert np.all(np.diff(ts) >= 0.0)
    assert np.max(np.diff(ts)) < 0.15
    assert ts[0] < 4.5 and ts[-1] > 5.0


def test_sustained_oscillation_is_flagged() -> None:
    y = 1.0 - np.cos(2 * np.pi * 1.2 * T) * (0.15 + 0.05 * np.exp(-T))
    f = run(good(), y)
    assert f.failure is not None and f.failure.oscillating == (False, True)
    assert_allclose(f["y2_settling_time"], CEILING)


def test_decaying_oscillation_is_not_a_failure() -> None:
    zeta, wn = 0.35, 6.0
    wd = wn * np.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * T) * (np.cos(wd * T) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * T))
    assert run(y).failure is None


def test_input_limit_cycle_is_flagged_as_oscillation() -> None:
    u = U_MID.copy()
    u[:, 1] = np.where(np.sin(2 * np.pi * 2.0 * T) > 0, 80.0, 0.0)  # EGR bang-bang
    f = run(good(), u=u)
    assert f.failure is not None and all(f.failure.oscillating)
    assert f["u_egr_effort"] > 100.0


def test_false_equilibrium_with_pinned_actuator_is_stalled() -> None:
    y = 0.3 * (1.0 - np.exp(-T / 0.2))  # stationary at 30 % of the step
    u = U_MID.copy()
    u[T > 0.5, 2] = 20.0  # VGT pinned at its lower bound
    f = run(y, u=u)
    assert f.failure is not None
    assert f.failure.stalled == (True, False)
    assert f.failure.pinned_inputs == ("u_vgt",)
    assert_allclose(f["y1_settling_time"], CEILING)
    assert_allclose(f["y1_steady_state_error"], 70.0, rtol=1e-6)
    assert f.failure.to_dict()["flags"] == ["y1:stalled"]


def test_offset_without_pinned_actuator_is_not_stalled() -> None:
    f = run(0.3 * (1.0 - np.exp(-T / 0.2)))
    assert f.failure is None  # bad, but through its steady-state error, not a flag
    assert f["y1_steady_state_error"] > 69.0


def test_failed_responses_score_worse_than_good_ones() -> None:
    base = run(good()).values
    for y in (1.0 - np.exp(-T / 3.0), 1.0 - np.cos(2 * np.pi * T) * 0.2):
        f = run(y).values
        assert f[EXTENDED.index("y1_settling_time")] > base[EXTENDED.index("y1_settling_time")]


def _chattering_input(amplitude: float, every: int = 2) -> np.ndarray:
    u = U_MID.copy()
    u[:, 1] += amplitude * np.where((np.arange(T.size) // every) % 2 == 0, 1.0, -1.0)
    return u


def test_input_chatter_flags_both_outputs_and_leaves_values_unchanged() -> None:
    smooth = run(good())
    f = run(good(), u=_chattering_input(0.5))
    assert f.failure is not None
    assert f.failure.chattering == (True, True)
    assert f.failure.unacceptable
    assert "y1:chattering" in f.failure.flags and "y2:chattering" in f.failure.flags
    # A verdict, not a feature: only the effort (total variation of u) sees the chatter.
    names = list(EXTENDED.names)
    same = [i for i, n in enumerate(names) if not n.endswith("_effort")]
    assert_allclose(f.values[same], smooth.values[same], atol=1e-12)


def test_small_input_jitter_and_output_noise_are_not_chatter() -> None:
    rng = np.random.default_rng(3)
    noisy = good() + rng.normal(0.0, 0.005, T.size)
    f = run(noisy, u=_chattering_input(0.1))  # 0.2 % moves: below the input step
    assert f.failure is None or not any(f.failure.chattering)


def test_a_transient_burst_is_not_chatter() -> None:
    # Input activity that dies out in the first half (a synthetic effort burst) is not chatter.
    u = _chattering_input(0.5)
    u[T > 2.0, 1] = U_MID[0, 1]
    f = run(good(), u=u)
    assert f.failure is None or not any(f.failure.chattering)


def test_output_limit_cycle_is_chatter() -> None:
    y2 = good() + 0.2 * np.where((np.arange(T.size) // 3) % 2 == 0, 1.0, -1.0) * (T > 1.0)
    f = run(good(), y2)
    assert f.failure is not None
    assert f.failure.chattering == (False, True)
    assert f.failure.output_failed(1) and not f.failure.output_failed(0)
