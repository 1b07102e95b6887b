"""Steady states and feedforward of AirPath4 against the plant spec's reference checks."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import UnreachableReferenceError
from mpctune.plant import (
    INPUT_LOWER,
    INPUT_UPPER,
    AirPath4,
    default_regions,
    feedforward,
    steady_state,
    u_nominal,
)
from mpctune.plant.steady import scaled_rates

PLANT = AirPath4()

# (theta, u, expected p_im [Pa] or None, expected F_egr or None): spec "reference checks".
SPEC_CHECKS = [
    ((1500, 110), (100, 80, 75), 146e3, 0.067),
    ((1800, 200), (100, 10, 60), 286e3, None),
    ((600, 6), (100, 80, 75), 101e3, None),
    ((1000, 30), (30, 60, 60), 87e3, 0.49),
]


@pytest.mark.parametrize(("theta", "u", "p_im", "f_egr"), SPEC_CHECKS)
def test_spec_reference_steady_states_within_3_percent(theta, u, p_im, f_egr):
    ss = steady_state(PLANT, u, theta)
    assert_allclose(ss.y[0], p_im, rtol=0.03)
    if f_egr is not None:
        assert_allclose(ss.y[1], f_egr, rtol=0.03)


def test_steady_state_is_an_equilibrium_with_consistent_egr_rate():
    ss = steady_state(PLANT, (100, 80, 75), (1500, 110))
    assert np.max(np.abs(scaled_rates(PLANT, ss.x, ss.u, ss.theta))) < 1e-9
    # F_egr = W_egr / (W_egr + W_c) at steady state: W_egr = W_ei − W_c from dp_im/dt = 0.
    assert 0.0 < ss.x[3] < 1.0


def test_closing_throttle_raises_egr_rate_and_lowers_boost():
    theta, egr_vgt = (1000, 30), (60, 60)
    open_ = steady_state(PLANT, (100, *egr_vgt), theta)
    closed = steady_state(PLANT, (30, *egr_vgt), theta)
    assert closed.y[1] > open_.y[1] + 0.05
    assert closed.y[0] < open_.y[0]


@pytest.mark.parametrize(
    ("theta", "reference"),
    [
        ((1000, 40), (106.4e3, 0.204)),
        ((1000, 160), (168.4e3, 0.067)),
        ((1400, 80), (128.0e3, 0.117)),
        ((1800, 160), (241.4e3, 0.125)),
    ],
)
def test_default_references_match_spec(theta, reference):
    region = default_regions().nearest(theta)
    assert_allclose(region.theta, theta)
    assert_allclose(region.reference, reference, rtol=0.01)


def test_feedforward_returns_nominal_inputs_at_grid_points():
    for region in default_regions():
        assert_allclose(region.u_ss, u_nominal(region.theta), atol=1e-9)


@pytest.mark.parametrize("offset", [(10e3, -0.03), (5e3, -0.02), (-5e3, 0.02)])
def test_feedforward_satisfies_equations_in_all_regions_for_offset_reference(offset):
    # (+10 kPa, −0.03) is the start point of the spec's step-response scenario.
    for region in default_regions():
        reference = region.reference + np.array(offset)
        ff = feedforward(reference, region.theta, plant=PLANT)
        assert_allclose(ff.y, reference, rtol=1e-12)
        assert np.max(np.abs(scaled_rates(PLANT, ff.x, ff.u, ff.theta))) < 1e-9
        assert np.all(ff.u >= INPUT_LOWER - 1e-9)
        assert np.all(ff.u <= INPUT_UPPER + 1e-9)


def test_unreachable_reference_is_refused_with_a_clear_message():
    with pytest.raises(UnreachableReferenceError, match="not reachable"):
        feedforward((400e3, 0.3), (1000, 40), plant=PLANT)


@pytest.mark.parametrize(
    ("theta", "u"),
    [
        ((885.3, 19.2), (48.0, 58.4, 73.9)),  # throttled, boost below ambient
        ((1051.5, 28.3), (44.2, 24.9, 47.0)),
        ((1255.7, 5.2), (64.6, 73.0, 45.0)),
        ((1078.5, 5.9), (35.7, 20.2, 54.0)),
        ((1900.0, 230.0), (95.0, 15.0, 80.0)),
        ((815.0, 247.9), (80.8, 65.8, 28.5)),  # u_nom has no EGR flow here (p_im > p_em)
    ],
)
def test_feedforward_reaches_references_made_by_the_plant(theta, u):
    """A reference produced by some admissible input is found (near-ambient, throttled)."""
    target = steady_state(PLANT, u, theta).y
    ff = feedforward(target, theta, plant=PLANT)
    assert_allclose(ff.y, target, rtol=1e-12)
    assert np.max(np.abs(scaled_rates(PLANT, ff.x, ff.u, ff.theta))) < 1e-9
    # The preferred solution is no farther from u_nom than the input that made the target.
    nominal = u_nominal(theta)
    assert np.sum((ff.u - nominal) ** 2) <= np.sum((np.array(u) - nominal) ** 2) + 1e-6


# --- Optimality of the feedforward at the step-response start points (issue 12) ---------

START_OFFSET = np.array([10e3, -0.03])  # the scenario's start-reference offset (Pa, -)


def _cost(u, theta):
    return float(np.sum(((np.asarray(u) - u_nominal(theta)) / 10.0) ** 2))


def _neighbour_on_curve(reference, theta, u, d_thr):
    """Inputs with the throttle moved by ``d_thr`` % producing ``reference`` (input-space
    Newton on (u_egr, u_vgt) over AirPath4 steady states; independent of ffsolve)."""
    from scipy import optimize

    x_guess = [None]

    def err(v):
        uu = np.clip([u[0] + d_thr, v[0], v[1]], INPUT_LOWER, INPUT_UPPER)
        ss = steady_state(PLANT, uu, theta, x_guess=x_guess[0])
        x_guess[0] = ss.x
        return (ss.y - reference) / np.array([1e3, 1e-3])

    sol = optimize.root(err, u[1:], method="hybr", options={"xtol": 1e-12})
    assert sol.success and np.max(np.abs(err(sol.x))) < 1e-6
    return np.array([u[0] + d_thr, *sol.x])


@pytest.mark.parametrize("region", list(default_regions()), ids=lambda r: f"region{r.index}")
def test_feedforward_start_point_is_the_constrained_minimum(region):
    """No feasible neighbour along the solution curve (throttle ±0.3 %, ±1.5 %) is cheaper.

    Tolerance: cost differences below 1e-6 (the objective is ~3–11; the solver stops at
    slope 1e-7 per 10 %) count as equal.  Before the fix, 7 regions kept SLSQP's failed
    iterate (throttle 97–100 %); the minimum is at 91–94 %.
    """
    theta = region.theta
    reference = region.reference + START_OFFSET
    ff = feedforward(reference, theta)
    assert_allclose(ff.y, reference, rtol=1e-9)
    assert np.all(ff.u >= INPUT_LOWER) and np.all(ff.u <= INPUT_UPPER)
    assert 90.0 < ff.u[0] < 95.0
    c0 = _cost(ff.u, theta)
    costs = {}
    for d in (-1.5, -0.3, 0.3, 1.5):
        if not INPUT_LOWER[0] <= ff.u[0] + d <= INPUT_UPPER[0]:
            continue
        u_n = _neighbour_on_curve(reference, theta, ff.u, d)
        costs[d] = _cost(u_n, theta)
        assert costs[d] >= c0 - 1e-6, f"cheaper neighbour at throttle {d:+} %: {u_n}"
    # First-order condition: the central slope along the curve vanishes (interior minimum).
    slope = (costs[0.3] - costs[-0.3]) / 0.6
    curvature = (costs[0.3] - 2 * c0 + costs[-0.3]) / 0.09
    assert abs(slope) < 0.02 * curvature * 0.3


def test_curve_minimum_recovers_the_minimum_from_a_poor_feasible_point():
    """From the point the old solver kept (throttle 97.3 % in region 0) the curve search
    returns the same minimum as the full solve, to 1e-4 %."""
    from mpctune.plant.ffcurve import curve_minimum, point_at
    from mpctune.plant.ffsolve import _FeedforwardProblem

    region = default_regions()[0]
    theta, reference = region.theta, region.reference + START_OFFSET
    ff = feedforward(reference, theta)
    problem = _FeedforwardProblem(PLANT, reference, np.asarray(theta), u_nominal(theta))
    z_poor = point_at(problem, problem.pack(ff.x, ff.u), 0, 9.73)
    assert z_poor is not None
    z = curve_minimum(problem, z_poor)
    assert_allclose(problem.unpack(z)[1], ff.u, atol=1e-4)


def test_feedforward_map_cache_key_covers_the_solver_code(tmp_path):
    """Editing the solver (or the curve search) changes the on-disk map's key."""
    import shutil
    from pathlib import Path

    from mpctune.plant import ffmap

    package_dir = Path(ffmap.__file__).resolve().parent
    for name in ffmap._SOLVER_MODULES:
        shutil.copy(package_dir / f"{name}.py", tmp_path / f"{name}.py")
    before = ffmap.solver_digest(tmp_path)
    assert before == ffmap.solver_digest()
    for name in ("ffsolve", "ffcurve"):
        with open(tmp_path / f"{name}.py", "a", encoding="utf-8") as fh:
            fh.write("\n# changed\n")
        after = ffmap.solver_digest(tmp_path)
        assert after != before
        before = after


def test_feedforward_without_egr_flow_keeps_the_inert_valve_at_nominal():
    """At 600 rpm / 194 mg the default reference has no EGR flow (p_im ≥ p_em); 20 kPa more
    boost keeps it so.  The EGR valve then affects no equation and its cost is minimal at
    u_nom's 40 %; the curve of (throttle, VGT) is still searched (cost no higher than the
    previous solver's 1.18496 for (90.124, 40, 24.115))."""
    from mpctune.plant.references import default_reference_map

    theta = np.array([600.0, 194.0])
    reference = np.asarray(default_reference_map().at(theta)) + np.array([20e3, 0.0])
    ff = feedforward(reference, theta, plant=PLANT)
    assert ff.x[0] >= ff.x[1]
    assert_allclose(ff.y, reference, atol=1e-12, rtol=1e-9)
    assert ff.u[1] == pytest.approx(40.0, abs=1e-9)
    assert _cost(ff.u, theta) <= 1.18496305 + 1e-6
