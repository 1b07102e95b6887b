"""The condensed QP and its solvers against independent high-accuracy solves."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import lsq_linear, minimize

from mpctune.mpc import (
    HIGH_ACCURACY,
    SCALING,
    OsqpQP,
    OsqpSettings,
    StateBounds,
    Weights,
    build_condensed_qp,
    qp_bounds,
    random_weights,
)
from mpctune.mpc.condensed import CondensedQP, QPBounds, prediction_matrices
from mpctune.mpc.fastpath import (
    FAST_BOX,
    FAST_STATE_BOUND,
    FAST_STATE_QP,
    FAST_UNCONSTRAINED,
    fast_qp_solve,
)

BOUNDS = StateBounds(
    lower=np.array([-np.inf, -np.inf, -np.inf, -4.0]), upper=np.array([np.inf, 3.0, np.inf, 4.0])
)


def _model(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    V = rng.standard_normal((4, 4)) + 2.0 * np.eye(4)
    A = V @ np.diag(rng.uniform(0.5, 0.97, 4)) @ np.linalg.inv(V)
    return A, 0.3 * rng.standard_normal((4, 3))


def _qp(seed: int, bounds: StateBounds = BOUNDS) -> tuple[CondensedQP, QPBounds]:
    rng = np.random.default_rng(seed)
    A, B = _model(rng)
    qp = build_condensed_qp(A, B, random_weights(rng), horizon=20, con_states=bounds.constrained)
    unit = SCALING.__class__(state=np.ones(4), input=np.full(3, 10.0))
    qb = qp_bounds(np.zeros(4), np.array([50.0, 40.0, 60.0]), horizon=20, scaling=unit,
                   state_bounds=bounds)  # fmt: skip
    return qp, qb


def _fast(
    qp: CondensedQP,
    qb: QPBounds,
    x0: np.ndarray,
    cap: float = 0.0,
    warm: np.ndarray | None = None,
) -> tuple[int, np.ndarray]:
    """The fast path; ``cap`` 0 stops before the dual active set (steps 1–2 only);
    ``warm`` None: a cold start."""
    U = np.zeros(qp.n_u)
    if warm is None:
        warm = np.zeros(qp.n_u + 1, dtype=np.int64)
    status, _ = fast_qp_solve(x0, qp.gain, qp.state_gain, qp.H_inv, qp.Phi_c, qp.Gamma_c,
                              qb.u_lo, qb.u_hi, qb.x_lo, qb.x_hi, U, cap, qp.Gamma_c_H_inv,
                              warm)  # fmt: skip
    return int(status), U


def _cost(A: np.ndarray, B: np.ndarray, w: Weights, x0: np.ndarray, U: np.ndarray) -> float:
    x, J = x0.copy(), 0.0
    for u in U.reshape(-1, 3):
        J += x @ w.Q @ x + u @ w.R @ u
        x = A @ x + B @ u
    return float(J + x @ w.P @ x)


def test_condensed_cost_equals_simulated_cost() -> None:
    rng = np.random.default_rng(3)
    A, B = _model(rng)
    w = random_weights(rng)
    qp = build_condensed_qp(A, B, w, horizon=8, con_states=np.array([3]))
    x0, U = rng.standard_normal(4), rng.standard_normal(24)
    lhs = _cost(A, B, w, x0, U) - _cost(A, B, w, x0, np.zeros(24))
    assert_allclose(lhs, U @ qp.H @ U + 2 * (qp.F @ x0) @ U, rtol=1e-10)
    Phi, Gamma = prediction_matrices(A, B, 8)
    assert_allclose(qp.Phi_c, Phi[3::4], rtol=0, atol=0)
    assert_allclose(qp.Gamma_c, Gamma[3::4], rtol=0, atol=0)


def test_unconstrained_optimum_is_the_linear_solve() -> None:
    qp, qb = _qp(0)
    x0 = np.array([0.1, -0.05, 0.02, 0.1])
    status, U = _fast(qp, qb, x0)
    assert status == FAST_UNCONSTRAINED
    assert_allclose(U, np.linalg.solve(qp.H, -qp.F @ x0), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_box_active_set_matches_bvls(seed: int) -> None:
    """Exact box solution = scipy's bounded-variable least squares on the same QP."""
    qp, qb = _qp(seed, StateBounds.unbounded())
    rng = np.random.default_rng(100 + seed)
    n_box = 0
    L = np.linalg.cholesky(qp.H)
    for _ in range(30):
        x0 = rng.standard_normal(4) * rng.uniform(1.0, 30.0)
        status, U = _fast(qp, qb, x0)
        assert status in (FAST_UNCONSTRAINED, FAST_BOX)
        n_box += status == FAST_BOX
        ref = lsq_linear(L.T, -np.linalg.solve(L, qp.F @ x0), bounds=(qb.u_lo, qb.u_hi),
                         method="bvls", tol=1e-14)  # fmt: skip
        assert_allclose(U, ref.x, atol=1e-8, rtol=0)
        assert np.all(qb.u_lo <= U) and np.all(qb.u_hi >= U)
    assert n_box >= 10  # the test exercises the active set


def _hard_reference(qp: CondensedQP, qb: QPBounds, x0: np.ndarray) -> np.ndarray:
    """Independent solve (scipy SLSQP) of the QP with the state bounds as hard constraints.

    When the hard problem is feasible the exact-penalty slack of the soft QP is zero, so
    both have the same solution.
    """
    n, f, free = qp.n_u, qp.F @ x0, qp.Phi_c @ x0
    hi = np.flatnonzero(np.isfinite(qb.x_hi))
    lo = np.flatnonzero(np.isfinite(qb.x_lo))
    G = np.vstack([-qp.Gamma_c[hi], qp.Gamma_c[lo]])
    g0 = np.concatenate([qb.x_hi[hi] - free[hi], free[lo] - qb.x_lo[lo]])
    res = minimize(
        lambda U: 0.5 * U @ qp.H @ U + f @ U,
        np.zeros(n),
        jac=lambda U: qp.H @ U + f,
        bounds=list(zip(qb.u_lo, qb.u_hi, strict=True)),
        constraints=[{"type": "ineq", "fun": lambda U: G @ U + g0, "jac": lambda U: G}],
        method="SLSQP",
        options={"ftol": 1e-15, "maxiter": 2000},
    )
    assert res.status == 0, res.message
    return np.asarray(res.x)


def test_osqp_soft_qp_matches_independent_solve_when_state_bounds_bind() -> None:
    tight = StateBounds(
        lower=np.array([-1.0, -np.inf, -np.inf, -0.5]), upper=np.array([np.inf, 0.3, np.inf, 0.5])
    )
    qp, qb = _qp(1, tight)
    rng = np.random.default_rng(9)
    workspace = OsqpQP(qp, qb, OsqpSettings())
    checked = 0
    for _ in range(40):
        x0 = rng.standard_normal(4) * 0.8
        status, _ = _fast(qp, qb, x0)
        if status != FAST_STATE_BOUND:
            continue
        sol = workspace.solve(x0, qb)
        assert sol.accurate and sol.slack_max < 1e-9
        assert_allclose(sol.U, _hard_reference(qp, qb, x0), atol=1e-6, rtol=0)
        if checked == 0:
            high = OsqpQP(qp, qb, HIGH_ACCURACY).solve(x0, qb)
            assert_allclose(sol.U, high.U, atol=1e-6, rtol=0)
        checked += 1
        if checked == 3:
            break
    assert checked == 3


@pytest.mark.parametrize("seed", range(4))
def test_dual_active_set_matches_independent_solves_when_state_bounds_bind(seed: int) -> None:
    """Where a state bound binds, the compiled dual active set gives the soft QP's optimum
    (OSQP at high accuracy, polished): the exact penalty leaves s = 0 there."""
    tight = StateBounds(
        lower=np.array([-1.0, -np.inf, -np.inf, -0.5]), upper=np.array([np.inf, 0.3, np.inf, 0.5])
    )
    qp, qb = _qp(seed, tight)
    rng = np.random.default_rng(50 + seed)
    soft = OsqpQP(qp, qb, HIGH_ACCURACY)
    cap = OsqpSettings().slack_linear
    solved = 0
    warm = np.zeros(qp.n_u + 1, dtype=np.int64)  # carried over, as in a closed loop
    for _ in range(60):
        x0 = rng.standard_normal(4) * rng.uniform(0.3, 3.0)
        if _fast(qp, qb, x0)[0] != FAST_STATE_BOUND:
            continue  # steps 1–2 settle it: covered above
        status, U = _fast(qp, qb, x0, cap)
        warm_status, U_warm = _fast(qp, qb, x0, cap, warm)
        assert warm_status == status
        assert_allclose(U_warm, U, atol=1e-9, rtol=0)  # the warm start changes no optimum
        ref = soft.solve(x0, qb)
        if status != FAST_STATE_QP:
            # Handed to OSQP: only where the soft optimum is not the hard one.
            assert status == FAST_STATE_BOUND and ref.slack_max > 1e-7
            continue
        assert ref.accurate and ref.slack_max < 1e-8
        assert_allclose(U, ref.U, atol=1e-6, rtol=0)
        assert np.all(qb.u_lo - 1e-12 <= U) and np.all(qb.u_hi + 1e-12 >= U)
        state = qp.Phi_c @ x0 + qp.Gamma_c @ U
        assert np.all(state <= qb.x_hi + 1e-9) and np.all(state >= qb.x_lo - 1e-9)
        solved += 1
    assert solved >= 5  # the scenario exercises the dual active set


def test_infeasible_hard_qp_is_left_to_the_soft_solver() -> None:
    """A bound the inputs cannot meet over the horizon: the dual method reports it, and the
    status stays FAST_STATE_BOUND (the soft QP on OSQP, with a positive slack)."""
    impossible = StateBounds(
        lower=np.full(4, -np.inf), upper=np.array([np.inf, np.inf, np.inf, -50.0])
    )
    qp, qb = _qp(2, impossible)
    x0 = np.array([0.0, 0.0, 0.0, 5.0])
    status, _ = _fast(qp, qb, x0, OsqpSettings().slack_linear)
    assert status == FAST_STATE_BOUND
    assert OsqpQP(qp, qb).solve(x0, qb).slack_max > 1.0


def test_failed_osqp_status_is_reported_not_raised() -> None:
    qp, qb = _qp(1)
    bad = OsqpSettings(max_iter=1, polishing=False, eps_abs=1e-12, eps_rel=1e-12)
    sol = OsqpQP(qp, qb, bad).solve(np.array([3.0, 3.0, -3.0, 3.0]), qb)
    assert not sol.accurate
    assert sol.status_val != 1


def test_a_full_working_set_never_takes_a_dependent_row() -> None:
    """A QP met on the higher-fidelity plant (region 1's entries, knob settings of the
    transfer benchmark) whose working set filled all n = 60 rows with another row still
    violated by rounding: adding it wrote past the working-set array, corrupting the heap of
    the compiled loop.  Now only a drop makes room; bounds-checked (``py_func``) and compiled
    alike, the solve settles or hands the sample to OSQP (−1), writing nothing out of place."""
    from pathlib import Path

    from mpctune.mpc.fastpath import dual_qp_solve

    q = np.load(Path(__file__).parent / "data" / "degenerate_qp.npz")
    args = [q[k] for k in ("U_unc", "H_inv", "Gamma_c", "GH", "d")]
    outcomes = []
    for solve in (dual_qp_solve.py_func, dual_qp_solve):
        U, warm = np.zeros(60), q["warm"].copy()
        it = solve(*args, int(q["n_box"]), float(q["cap"]), U, int(q["max_iter"]), warm)
        outcomes.append(it)
        if it > 0:  # settled: the rows hold at U
            Gamma_c, d = args[2], args[4]
            rows = np.concatenate([U, -U, Gamma_c @ U, -(Gamma_c @ U)])
            assert np.all(rows[np.isfinite(d)] <= d[np.isfinite(d)] + 1e-6)
    assert outcomes[0] == outcomes[1]
