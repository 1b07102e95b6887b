"""Benchmark: one closed-loop step-response evaluation (constrained MPC on AirPath4).

Compares, for a fixed set of candidate tunings on several regions,

- the evaluation the tuner runs: :func:`mpctune.sim.step_response` (QP build + compiled loop
  with the exact fast path and OSQP fallback);
- the lower bound: the same compiled loop and plant code with the clipped unconstrained
  first-move gain (also built per evaluation);
- the naive loop: OSQP set up from scratch at every sample (same plant kernel);
- accuracy: features (EXTENDED set) against a high-accuracy reference closed loop in which
  every sample's QP is solved by OSQP at eps 1e-9 with polishing (on 8 of the cases).

Timings are medians over interleaved repeats of the process CPU time (the machine is
shared: wall time there mostly measures preemption; wall medians are printed too, and
equal CPU time on an idle machine since everything is single-threaded).  Last line:
``closed_loop eval_ms=<median> ratio_to_unconstrained=<R> speedup_vs_naive=<S>
max_score_rel_err=<E>`` where E is the largest relative feature error, with the
denominator floored at 1e-3 (feature units: %, s) so that features that are zero (no
overshoot) do not divide by zero.
"""

from __future__ import annotations

import os

# Small dense algebra: BLAS threads only contend on the shared 2-core machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time
from collections.abc import Callable

import numpy as np

from mpctune.features import EXTENDED, response_features, step_features
from mpctune.mpc import OsqpSettings, RegionController, Weights, random_weights
from mpctune.mpc.osqp_qp import solve_once
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER
from mpctune.plant import Region, default_regions
from mpctune.sim import N_STEPS, TS, StepResponse, normalise, start_point, step_response
from mpctune.sim.loop import run_compiled_loop
from mpctune.sim.scenario import AirPath4Stepper, airpath4_params

REGIONS = (0, 5, 11)
REPEATS = 7
NAIVE_CASES = 3
REFERENCE_CASES = 8
#: The reference QP solves: OSQP at eps 1e-9 with polishing (exact active set when it succeeds).
REFERENCE = OsqpSettings(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000, polishing=True)
REL_FLOOR = 1e-3


def candidates() -> list[Weights]:
    """Fixed tunings: default, faster, near the R floor (inputs saturate), boost-weighted,
    and four random draws."""
    rng = np.random.default_rng(2024)
    fixed = [
        Weights.default(),
        Weights(np.eye(4), np.eye(4), 0.3 * np.eye(3)),
        Weights(np.eye(4), np.eye(4), 0.01 * np.eye(3)),
        Weights(np.eye(4), np.diag([10.0, 1.0, 1.0, 0.1]), 0.05 * np.eye(3)),
    ]
    return fixed + [random_weights(rng) for _ in range(4)]


def unconstrained_eval(region: Region, w: Weights) -> None:
    """Lower bound: build the gain, run the compiled loop with the clipped gain."""
    ctrl = RegionController(region, w).setup()
    sp = start_point(region)
    run_compiled_loop(
        ctrl, np.array(sp.x), region.theta, n_steps=N_STEPS, dt=TS,
        params=airpath4_params(), fixed_gain=True,
    )  # fmt: skip


def naive_eval(region: Region, w: Weights) -> None:
    """OSQP set up from scratch at every sample, same plant kernel."""
    ctrl = RegionController(region, w).setup()
    sp = start_point(region)
    sim = AirPath4Stepper(sp.x, airpath4_params())
    bounds = ctrl.bounds(region.x_ss, region.u_ss)
    for k in range(N_STEPS + 1):
        x0 = (sim.mpc_state - region.x_ss) / ctrl.scaling.state
        U = solve_once(ctrl.qp, x0, bounds).U
        u = np.clip(region.u_ss + ctrl.scaling.input * U[:3], INPUT_LOWER, INPUT_UPPER)
        if k < N_STEPS:
            sim.make_step(u, region.theta, TS)


def reference_features(region: Region, w: Weights) -> np.ndarray:
    """Features of the closed loop with every QP solved by OSQP at eps 1e-9 (polished)."""
    ctrl = RegionController(region, w, solver="osqp", osqp_settings=REFERENCE).setup()
    sp = start_point(region)
    sim = AirPath4Stepper(sp.x, airpath4_params())
    y = np.zeros((N_STEPS + 1, 2))
    u = np.zeros((N_STEPS + 1, 3))
    for k in range(N_STEPS + 1):
        y[k] = sim.outputs
        u[k] = ctrl.make_step(sim.mpc_state)
        if k < N_STEPS:
            sim.make_step(u[k], region.theta, TS)
    t = np.arange(N_STEPS + 1) * TS
    f = step_features(t, normalise(y, np.asarray(region.reference)), u=u, feature_set=EXTENDED)
    return np.asarray(f.values)


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall, process CPU) time of ``fn()`` [s]."""
    c0, t0 = time.process_time(), time.perf_counter()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def median_ms(samples: list[tuple[float, float]]) -> tuple[float, float]:
    """Median (wall, CPU) [ms]."""
    arr = np.asarray(samples)
    return float(np.median(arr[:, 0]) * 1e3), float(np.median(arr[:, 1]) * 1e3)


def main() -> None:
    regions = default_regions()
    cases = [(regions[i], w) for i in REGIONS for w in candidates()]
    for region, w in cases:  # compile, cache start points
        step_response(region, w)
        unconstrained_eval(region, w)
    t_mpc: list[tuple[float, float]] = []
    t_unc: list[tuple[float, float]] = []
    responses: list[StepResponse] = []
    for _ in range(REPEATS):
        for region, w in cases:
            t_mpc.append(timed(lambda r=region, w=w: responses.append(step_response(r, w))))
            t_unc.append(timed(lambda r=region, w=w: unconstrained_eval(r, w)))
    t_naive = [
        timed(lambda r=r, w=w: naive_eval(r, w)) for r, w in cases[:: len(cases) // NAIVE_CASES]
    ]
    stats = [r.stats for r in responses[: len(cases)]]
    n_solves = sum(s.n_solves for s in stats)
    print(
        f"cases: {len(cases)} (regions {REGIONS} x {len(candidates())} tunings), {REPEATS} repeats"
    )
    print(
        "QP paths over one pass: "
        f"unconstrained {sum(s.n_unconstrained for s in stats) / n_solves:.1%}, "
        f"box {sum(s.n_box for s in stats) / n_solves:.1%}, "
        f"osqp {sum(s.n_osqp for s in stats) / n_solves:.1%}, "
        f"failed {sum(s.n_failed for s in stats)}"
    )
    errs = []
    step = len(cases) // REFERENCE_CASES
    for (region, w), resp in list(zip(cases, responses[: len(cases)], strict=True))[::step]:
        ref = reference_features(region, w)
        fast = np.asarray(response_features(resp, EXTENDED).values)
        errs.append(float(np.max(np.abs(fast - ref) / np.maximum(np.abs(ref), REL_FLOOR))))
    (w_mpc, c_mpc), (w_unc, c_unc), (w_naive, c_naive) = map(median_ms, (t_mpc, t_unc, t_naive))
    print(f"median wall ms: mpc {w_mpc:.2f}, unconstrained gain {w_unc:.2f}, naive {w_naive:.1f}")
    print(f"median CPU ms:  mpc {c_mpc:.2f}, unconstrained gain {c_unc:.2f}, naive {c_naive:.1f}")
    print(
        f"closed_loop eval_ms={c_mpc:.3f} ratio_to_unconstrained={c_mpc / c_unc:.3f} "
        f"speedup_vs_naive={c_naive / c_mpc:.1f} max_score_rel_err={max(errs):.2e}"
    )


if __name__ == "__main__":
    main()
