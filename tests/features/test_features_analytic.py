"""Feature values on analytic first- and second-order step responses vs closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.features import EXTENDED, PAPER_8, step_features

T_COARSE = np.linspace(0.0, 5.0, 251)  # the spec's 20 ms grid
T_FINE = np.linspace(0.0, 5.0, 50001)  # 0.1 ms


def first_order(t: np.ndarray, tau: float, gain: float = 1.0) -> np.ndarray:
    return gain * (1.0 - np.exp(-t / tau))


def second_order(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    wd = wn * np.sqrt(1.0 - zeta**2)
    phase = zeta / np.sqrt(1.0 - zeta**2)
    return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + phase * np.sin(wd * t))


def pair(y1: np.ndarray, y2: np.ndarray | None = None) -> np.ndarray:
    return np.column_stack([y1, y1 if y2 is None else y2])


def features(t: np.ndarray, y: np.ndarray) -> dict[str, float]:
    return step_features(t, y, u=np.full((t.size, 3), 50.0)).as_dict()


@pytest.mark.parametrize("tau", [0.15, 0.3, 0.6])
def test_first_order_matches_closed_form(tau: float) -> None:
    f = features(T_COARSE, pair(first_order(T_COARSE, tau)))
    # 1 % settling of 1 − exp(−t/τ) around its final value is τ·ln(1/(0.01 + δ)), with δ the
    # residual e^{−t/τ} over the tail that defines the final value (τ·ln 100 as δ → 0);
    # linear interpolation on 20 ms costs < 2 ms.
    delta = np.mean(np.exp(-T_COARSE[-26:] / tau))
    assert_allclose(f["y1_settling_time"], tau * np.log(1.0 / (0.01 + delta)), atol=2e-3)
    assert f["y1_overshoot"] == 0.0 and f["y1_undershoot"] == 0.0
    assert f["y1_steady_state_error"] == 0.0
    # IAE = τ(1 − e^{−T/τ}); the trapezoid's relative error is ≈ (Δt/τ)²/12.
    rtol = 1.5 * (0.02 / tau) ** 2 / 12
    assert_allclose(f["y1_iae"], tau * (1.0 - np.exp(-5.0 / tau)), rtol=rtol)


@pytest.mark.parametrize("zeta", [0.2, 0.45, 0.7])
def test_second_order_overshoot_matches_closed_form(zeta: float) -> None:
    wn = 8.0  # fast enough that the tail mean equals 1 to < 1e-6
    f = features(T_FINE, pair(second_order(T_FINE, zeta, wn)))
    expected = 100.0 * np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta**2))
    assert_allclose(f["y1_overshoot"], expected, atol=1e-4)
    assert f["y1_undershoot"] == 0.0


@pytest.mark.parametrize(
    ("zeta", "wn", "grazing"),
    [(0.5, 4.0, False), (0.7, 6.0, False), (0.9, 3.0, False), (0.3, 5.0, True)],
)
def test_second_order_settling_time(zeta: float, wn: float, grazing: bool) -> None:
    t = np.linspace(0.0, 5.0, 2001)
    ts = features(t, pair(second_order(t, zeta, wn)))["y1_settling_time"]
    # Reference: last time |y − 1| > 1 % on a 10 µs grid (the standard definition), and the
    # same for the inner edge of the soft band (1 % − tolerance).
    tf = np.linspace(0.0, 5.0, 500001)
    yf = second_order(tf, zeta, wn)
    outer, inner = (tf[np.flatnonzero(np.abs(yf - 1.0) > b)[-1]] for b in (0.01, 0.008))
    if not grazing:  # the last lobe crosses the band steeply: the standard value
        assert_allclose(ts, outer, atol=3e-3)
    else:  # (ζ = 0.3) the last lobe peaks just above the band: partly counted, continuously
        assert outer + 1e-3 < ts < inner
    # ... and below the envelope bound −ln(0.01·√(1−ζ²))/(ζ ωn).
    assert ts <= -np.log(0.01 * np.sqrt(1 - zeta**2)) / (zeta * wn) + 1e-3


def test_non_minimum_phase_undershoot_matches_closed_form() -> None:
    # G(s) = (1 − a s)/((τ1 s + 1)(τ2 s + 1)): y = 1 + c1 e^{−t/τ1} + c2 e^{−t/τ2}.
    a, tau1, tau2 = 0.2, 0.4, 0.1
    c1 = -(tau1 + a) / (tau1 - tau2)
    c2 = (tau2 + a) / (tau1 - tau2)
    y = 1 + c1 * np.exp(-T_FINE / tau1) + c2 * np.exp(-T_FINE / tau2)
    t_min = np.log(-c2 * tau1 / (c1 * tau2)) / (1 / tau2 - 1 / tau1)
    y_min = 1 + c1 * np.exp(-t_min / tau1) + c2 * np.exp(-t_min / tau2)
    f = features(T_FINE, pair(y))
    assert_allclose(f["y1_undershoot"], -100.0 * y_min, atol=1e-5)


def test_steady_state_error_and_band_around_final_value() -> None:
    tau = 0.3
    f = features(T_COARSE, pair(first_order(T_COARSE, tau, gain=0.9)))
    assert_allclose(f["y1_steady_state_error"], 10.0, atol=1e-4)
    # The band is ±1 % of the step around the final value 0.9.
    assert_allclose(f["y1_settling_time"], tau * np.log(0.9 / 0.01), atol=2e-3)
    assert f["y1_overshoot"] == 0.0


def test_outputs_are_kept_apart() -> None:
    y1 = first_order(T_COARSE, 0.2)
    y2 = second_order(T_COARSE, 0.3, 5.0)
    f = features(T_COARSE, pair(y1, y2))
    assert f["y1_overshoot"] == 0.0
    assert f["y2_overshoot"] > 30.0
    assert f["y2_settling_time"] > f["y1_settling_time"]
    swapped = features(T_COARSE, pair(y2, y1))
    assert_allclose(swapped["y1_overshoot"], f["y2_overshoot"], rtol=1e-12)
    assert_allclose(swapped["y2_settling_time"], f["y1_settling_time"], rtol=1e-12)


def test_effort_is_total_variation_in_ten_percent_units() -> None:
    u = np.zeros((T_COARSE.size, 3))
    u[:, 0] = 50.0 + 5.0 * np.sin(2 * np.pi * T_COARSE)  # 5 periods × 4 × 5 % = 100 %
    u[:, 1] = np.where(T_COARSE > 1.0, 30.0, 40.0)  # one 10 % move
    u[:, 2] = 40.0
    f = step_features(T_COARSE, pair(first_order(T_COARSE, 0.3)), u=u).as_dict()
    assert_allclose(f["u_thr_effort"], 10.0, rtol=2e-3)
    assert_allclose(f["u_egr_effort"], 1.0, rtol=1e-12)
    assert f["u_vgt_effort"] == 0.0


def test_small_excursions_inside_tolerance_are_zero() -> None:
    y = first_order(T_COARSE, 0.3)
    y[:5] -= 0.001  # 0.1 % dip, inside the 0.2 % tolerance
    y[100:] += 0.0015  # settles 0.15 % high: no steady-state error either
    f = step_features(T_COARSE, pair(y), feature_set=PAPER_8).as_dict()
    assert f["y1_undershoot"] == 0.0
    assert f["y1_steady_state_error"] == 0.0
    assert set(f) == set(PAPER_8.names)
    assert EXTENDED.names[:8] == PAPER_8.names
