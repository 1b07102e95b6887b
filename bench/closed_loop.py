"""Benchmark: one closed-loop step-response evaluation (constrained MPC on AirPath4).

For a fixed set of candidate tunings in two scenarios,

- ``grid``: the spec's step in regions 0, 5 and 11 (what the tuner evaluates; bounds bind
  only for a few samples);
- ``edge``: the spec's step at operating points on the envelope's high-load edge
  (2000 rpm / 250 mg and 1800 rpm / 250 mg; built like a region, reference r(θ) = the
  steady state at u_nom(θ)).  At 2000/250 the steady state needs p_em ≈ 409 kPa, above the
  spec's 400 kPa bound, so the state bound binds at every sample; at 1800/250 the start
  state is above it (p_em ≈ 421 kPa) and aggressive tunings saturate the inputs,

it times

- the evaluation the tuner runs: :func:`mpctune.sim.step_response` (QP build + compiled
  loop: exact fast path — closed form, box active set, and the dual active set where a
  state bound binds — with OSQP on the soft-bounded QP only where it differs from the hard
  one);
- the lower bound: the same compiled loop and plant with the clipped unconstrained
  first-move gain (also built per evaluation);
- the fair baseline, ``osqp_warm``: per evaluation the same condensed QP is built and OSQP
  is set up once, then every sample only ``update(q=..., l=..., u=...)``s the vectors and
  solves warm-started (``warm_start`` with the previous solution shifted by one sample, or
  OSQP's own warm start from the previous solution: whichever is faster at the accuracy
  below).  Its QP is the hard-bounded one (input box and two-sided state-bound rows, no
  slacks: the project's soft QP has the same optimum whenever the hard one is feasible);
  when OSQP reports it infeasible, the sample is re-solved on a soft-bounded workspace
  (the project's formulation, set up once too) and counted.  Same plant kernel, same
  clipping; the loop is Python calling the compiled plant step.  Its tolerance is matched:
  eps_abs = eps_rel and polishing are chosen, over a grid, as the fastest setting whose
  closed-loop features match the project's on every case to ``MATCH_TOL`` (relative, with
  the denominator floored at ``REL_FLOOR`` in feature units %, s);
- accuracy of the project itself: features against a closed loop in which every QP is
  solved by OSQP at eps 1e-9 with polishing (a subset of the cases).

Timings are medians over interleaved repeats of the process CPU time (the machine is
shared: wall time mostly measures preemption; wall medians and the load average are
printed too).  ``eval_ms`` is the mean over cases of each case's median; the ratios are
ratios of those sums (the time to evaluate the whole case set).  Last line::

    closed_loop eval_ms=<t> ratio_to_unconstrained=<r> speedup_vs_osqp_warm=<s>
    osqp_eps=<e> constrained_share=<c> max_feature_rel_err=<e2>

``constrained_share`` is the fraction of all QPs in which a bound is active (not solved
by the unconstrained closed form); ``max_feature_rel_err`` is the largest relative feature
difference between the baseline at ``osqp_eps`` and the project's evaluation.

Measured 2026-12-17 (shared 2-core machine, load average 1.2–2.8; CPU medians): grid
5.24 ms against 138.9 ms for osqp_warm (26.5×); edge 10.7 ms against 156.2 ms (14.6×;
every one of the 2010 state-bound QPs solved by the dual active set, none left to OSQP);
all 40 cases 19.6×, constrained_share 0.223, eps 1e-5 without polishing; the project's
features match the eps-1e-9 polished reference to 1.5e-8.  Before the dual active set the
edge cases took 388 ms (the soft QP's 80 slacks cost OSQP ~119 iterations per QP) and the
whole set was 1.2×.
"""

from __future__ import annotations

import os

# Small dense algebra: BLAS threads only contend on the shared 2-core machine.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any, TypeVar

import numpy as np
import osqp
import scipy.sparse as sp

from mpctune.features import EXTENDED, response_features, step_features
from mpctune.mpc import OsqpSettings, RegionController, Weights, random_weights
from mpctune.mpc.osqp_qp import OsqpQP
from mpctune.mpc.scaling import INPUT_LOWER, INPUT_UPPER
from mpctune.plant import default_regions
from mpctune.plant.regions import build_region
from mpctune.sim import N_STEPS, TS, normalise, start_point, step_response
from mpctune.sim.loop import run_compiled_loop
from mpctune.sim.scenario import AirPath4Stepper, RegionRef, airpath4_params

T = TypeVar("T")

GRID_REGIONS = (0, 5, 11)
EDGE_THETAS = ((2000.0, 250.0), (1800.0, 250.0))
REPEATS = 5
#: The reference QP solves: OSQP at eps 1e-9 with polishing (exact active set when it succeeds).
REFERENCE = OsqpSettings(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000, polishing=True)
REFERENCE_CASES = 8
REL_FLOOR = 1e-3
#: Largest relative feature difference from the project's evaluation the baseline may have.
MATCH_TOL = 1e-3
EPS_GRID = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8)
MAX_ITER = 20000

_SOLVED = (int(osqp.SolverStatus.OSQP_SOLVED), int(osqp.SolverStatus.OSQP_SOLVED_INACCURATE))
BASELINE_DEFINITION = (
    "osqp_warm: same condensed QP (hard input box + two-sided state-bound rows), OSQP set up "
    "once per controller, per sample update(q, l, u) + warm-started solve, same plant kernel "
    "and clipping, soft-QP fallback when OSQP reports infeasible; eps/polish the fastest "
    f"matching the project's features to {MATCH_TOL:g}"
)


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


@dataclass(frozen=True)
class Case:
    scenario: str
    region: RegionRef
    weights: Weights


def cases() -> list[Case]:
    """The grid and edge scenarios, each over every candidate tuning."""
    regions = default_regions()
    edge = [
        build_region(12 + k, th, regions.reference_map.at(th)) for k, th in enumerate(EDGE_THETAS)
    ]
    out = [Case("grid", regions[i], w) for i in GRID_REGIONS for w in candidates()]
    return out + [Case("edge", r, w) for r in edge for w in candidates()]


@dataclass(frozen=True)
class BaselineConfig:
    eps: float
    polishing: bool
    shifted: bool  # warm start with the previous solution shifted by one sample

    def label(self) -> str:
        warm = "shifted" if self.shifted else "previous"
        return f"eps={self.eps:g} polish={int(self.polishing)} warm={warm}"


@dataclass
class BaselineRun:
    y: np.ndarray
    u: np.ndarray
    iterations: int
    fallbacks: int
    failed: int


class WarmOsqpLoop:
    """The fair baseline: OSQP set up once for a controller, warm-started every sample."""

    def __init__(self, region: RegionRef, weights: Weights, config: BaselineConfig) -> None:
        ctrl = RegionController(region, weights).setup()
        qp = ctrl.qp
        self.region, self.config, self.ctrl = region, config, ctrl
        self.x_ss = np.asarray(region.x_ss, dtype=np.float64)
        self.u_ss = np.asarray(region.u_ss, dtype=np.float64)
        self.bounds = ctrl.bounds(self.x_ss, self.u_ss)
        b = self.bounds
        self.n, self.nc = qp.n_u, qp.n_con
        self.F, self.Phi_c = qp.F, qp.Phi_c
        self.s_x, self.s_u = ctrl.scaling.state, ctrl.scaling.input
        A = sp.vstack([sp.eye(self.n), sp.csc_matrix(qp.Gamma_c)], format="csc")
        self.lo = np.concatenate([b.u_lo, b.x_lo])
        self.hi = np.concatenate([b.u_hi, b.x_hi])
        self.solver = osqp.OSQP()
        self.solver.setup(
            sp.triu(sp.csc_matrix(qp.H), format="csc"), np.zeros(self.n), A, self.lo.copy(),
            self.hi.copy(), verbose=False, eps_abs=config.eps, eps_rel=config.eps,
            max_iter=MAX_ITER, polishing=config.polishing, warm_starting=True,
        )  # fmt: skip
        self.soft: OsqpQP | None = None
        n_con_states = len(qp.con_states)
        self._shift_x = np.r_[np.arange(3, self.n), np.arange(self.n - 3, self.n)]
        state_rows = np.r_[
            np.arange(n_con_states, self.nc), np.arange(self.nc - n_con_states, self.nc)
        ]
        self._shift_y = np.r_[self._shift_x, self.n + state_rows]

    def _soft_solve(self, x0: np.ndarray) -> tuple[np.ndarray | None, int]:
        if self.soft is None:
            st = self.config
            settings = OsqpSettings(
                eps_abs=st.eps, eps_rel=st.eps, max_iter=MAX_ITER, polishing=st.polishing
            )
            self.soft = OsqpQP(self.ctrl.qp, self.bounds, settings)
        sol = self.soft.solve(x0, self.bounds)
        return (sol.U if sol.usable else None), sol.iterations

    def run(self) -> BaselineRun:
        sp0 = start_point(self.region)
        sim = AirPath4Stepper(sp0.x, airpath4_params())
        theta = np.asarray(self.region.theta, dtype=np.float64)
        y = np.zeros((N_STEPS + 1, 2))
        u = np.zeros((N_STEPS + 1, 3))
        lo, hi = self.lo.copy(), self.hi.copy()
        n, iters, fallbacks, failed = self.n, 0, 0, 0
        U = np.zeros(n)
        for k in range(N_STEPS + 1):
            x = sim.mpc_state
            y[k] = x[[0, 3]]
            x0 = (x - self.x_ss) / self.s_x
            free = self.Phi_c @ x0
            lo[n:] = self.lo[n:] - free
            hi[n:] = self.hi[n:] - free
            self.solver.update(q=self.F @ x0, l=lo, u=hi)
            res = self.solver.solve(raise_error=False)
            iters += int(res.info.iter)
            if int(res.info.status_val) in _SOLVED and np.all(np.isfinite(res.x)):
                U = np.asarray(res.x)
                if self.config.shifted:
                    self.solver.warm_start(x=U[self._shift_x], y=np.asarray(res.y)[self._shift_y])
            else:
                fallbacks += 1
                Us, it = self._soft_solve(x0)
                iters += it
                if Us is None:
                    failed += 1
                    Us = np.clip(self.ctrl.qp.gain @ x0, self.bounds.u_lo, self.bounds.u_hi)
                U = Us
            U = np.clip(U, self.bounds.u_lo, self.bounds.u_hi)
            u[k] = np.clip(self.u_ss + self.s_u * U[:3], INPUT_LOWER, INPUT_UPPER)
            if k < N_STEPS:
                sim.make_step(u[k], theta, TS)
        return BaselineRun(y=y, u=u, iterations=iters, fallbacks=fallbacks, failed=failed)


def loop_features(region: RegionRef, y: np.ndarray, u: np.ndarray) -> np.ndarray:
    """EXTENDED features of a closed loop's outputs and inputs."""
    t = np.arange(N_STEPS + 1) * TS
    f = step_features(t, normalise(y, np.asarray(region.reference)), u=u, feature_set=EXTENDED)
    return np.asarray(f.values)


def rel_err(a: np.ndarray, b: np.ndarray) -> float:
    """Largest relative difference of ``a`` from ``b`` (denominator floored at REL_FLOOR)."""
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), REL_FLOOR)))


def baseline_eval(case: Case, config: BaselineConfig) -> BaselineRun:
    return WarmOsqpLoop(case.region, case.weights, config).run()


def unconstrained_eval(case: Case) -> None:
    """Lower bound: build the gain, run the compiled loop with the clipped gain."""
    ctrl = RegionController(case.region, case.weights).setup()
    sp0 = start_point(case.region)
    run_compiled_loop(
        ctrl, np.array(sp0.x), case.region.theta, n_steps=N_STEPS, dt=TS,
        params=airpath4_params(), fixed_gain=True,
    )  # fmt: skip


def reference_features(case: Case) -> np.ndarray:
    """Features of the closed loop with every QP solved by OSQP at eps 1e-9 (polished)."""
    region = case.region
    ctrl = RegionController(region, case.weights, solver="osqp", osqp_settings=REFERENCE).setup()
    sim = AirPath4Stepper(start_point(region).x, airpath4_params())
    y = np.zeros((N_STEPS + 1, 2))
    u = np.zeros((N_STEPS + 1, 3))
    for k in range(N_STEPS + 1):
        y[k] = sim.outputs
        u[k] = ctrl.make_step(sim.mpc_state)
        if k < N_STEPS:
            sim.make_step(u[k], region.theta, TS)
    return loop_features(region, y, u)


def timed(fn: Callable[[], T]) -> tuple[tuple[float, float], T]:
    """((wall, process CPU) time [s], result) of ``fn()``."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    return (time.perf_counter() - t0, time.process_time() - c0), out


def choose_baseline(
    all_cases: Sequence[Case], project_F: Sequence[np.ndarray]
) -> tuple[BaselineConfig, float]:
    """The fastest baseline setting matching the project's features to MATCH_TOL on every case."""
    best: tuple[float, BaselineConfig, float] | None = None
    for polishing in (False, True):
        for shifted in (False, True):
            for eps in EPS_GRID:  # loosest first: the first match is this family's fastest
                config = BaselineConfig(eps, polishing, shifted)
                cpu, err = 0.0, 0.0
                for case, F in zip(all_cases, project_F, strict=True):
                    (_, c_s), run = timed(partial(baseline_eval, case, config))
                    cpu += c_s
                    err = max(err, rel_err(loop_features(case.region, run.y, run.u), F))
                print(f"  baseline {config.label()}: cpu {cpu * 1e3:.0f} ms/pass, ", end="")
                print(f"max_feature_rel_err {err:.2e}", flush=True)
                if err <= MATCH_TOL:
                    if best is None or cpu < best[0]:
                        best = (cpu, config, err)
                    break
    if best is None:
        raise SystemExit(f"no baseline setting matches the project's features to {MATCH_TOL}")
    return best[1], best[2]


def median_ms(samples: list[tuple[float, float]]) -> tuple[float, float]:
    """Median (wall, CPU) [ms]."""
    arr = np.asarray(samples)
    return float(np.median(arr[:, 0]) * 1e3), float(np.median(arr[:, 1]) * 1e3)


def shares(stats: Sequence[Any]) -> tuple[float, float, float, float]:
    """(active-bound share, box share, dual-active-set share, OSQP share) of all QPs."""
    n = sum(s.n_solves for s in stats)
    return (
        1.0 - sum(s.n_unconstrained for s in stats) / n,
        sum(s.n_box for s in stats) / n,
        sum(s.n_state_qp for s in stats) / n,
        sum(s.n_osqp for s in stats) / n,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=REPEATS)
    args = parser.parse_args()
    all_cases = cases()
    print(f"load average at start: {os.getloadavg()[0]:.2f}")
    responses = [step_response(c.region, c.weights) for c in all_cases]  # compile, cache starts
    for c in all_cases:
        unconstrained_eval(c)
    project_F = [np.asarray(response_features(r, EXTENDED).values) for r in responses]
    print("choosing the baseline's tolerance (fastest setting matching the project's features):")
    config, match_err = choose_baseline(all_cases, project_F)
    print(f"baseline chosen: {config.label()}")

    n = len(all_cases)
    t_mpc: list[list[tuple[float, float]]] = [[] for _ in range(n)]
    t_unc: list[list[tuple[float, float]]] = [[] for _ in range(n)]
    t_osqp: list[list[tuple[float, float]]] = [[] for _ in range(n)]
    runs: list[BaselineRun] = []
    for rep in range(args.repeats):
        for i, c in enumerate(all_cases):
            t_mpc[i].append(timed(partial(step_response, c.region, c.weights))[0])
            t_unc[i].append(timed(partial(unconstrained_eval, c))[0])
            t, run = timed(partial(baseline_eval, c, config))
            t_osqp[i].append(t)
            if rep == 0:
                runs.append(run)
    med = {
        name: np.array([median_ms(s) for s in t])
        for name, t in (("mpc", t_mpc), ("unc", t_unc), ("osqp", t_osqp))
    }
    errs = [
        rel_err(loop_features(c.region, r.y, r.u), F)
        for c, r, F in zip(all_cases, runs, project_F, strict=True)
    ]

    print(
        f"cases: {n} = {len(candidates())} tunings x (grid regions {GRID_REGIONS} + edge "
        f"points {EDGE_THETAS}); {args.repeats} repeats"
    )
    print(BASELINE_DEFINITION)
    for scen in ("grid", "edge", "all"):
        idx = [i for i, c in enumerate(all_cases) if scen in ("all", c.scenario)]
        active, box_share, dual_share, osqp_share = shares([responses[i].stats for i in idx])
        cpu = {k: v[idx, 1].sum() for k, v in med.items()}
        wall = {k: v[idx, 0].sum() for k, v in med.items()}
        print(
            f"{scen}: {len(idx)} cases, QPs with an active bound {active:.1%} "
            f"(box {box_share:.1%}, state bound: dual active set {dual_share:.1%}, "
            f"OSQP {osqp_share:.1%}); "
            f"mean of per-case median CPU ms: "
            f"mpc {cpu['mpc'] / len(idx):.2f}, unconstrained {cpu['unc'] / len(idx):.2f}, "
            f"osqp_warm {cpu['osqp'] / len(idx):.2f} (speedup {cpu['osqp'] / cpu['mpc']:.1f}x); "
            f"wall ms: mpc {wall['mpc'] / len(idx):.2f}, osqp_warm {wall['osqp'] / len(idx):.2f}"
        )
    print(
        f"baseline: {sum(r.iterations for r in runs) / (n * (N_STEPS + 1)):.1f} OSQP "
        f"iterations/QP, {sum(r.fallbacks for r in runs)} soft-QP fallbacks, "
        f"{sum(r.failed for r in runs)} failed solves"
    )
    st = [r.stats for r in responses]
    n_osqp = sum(s.n_osqp for s in st)
    b0 = WarmOsqpLoop(all_cases[0].region, all_cases[0].weights, config).bounds
    n_slack = int(np.isfinite(b0.x_lo).sum() + np.isfinite(b0.x_hi).sum())
    print(
        f"project: {sum(s.n_state_qp for s in st)} QPs on the dual active set, "
        f"{n_osqp} on OSQP (soft-bounded: {n_slack} slacks), "
        f"{sum(s.osqp_iterations for s in st) / max(n_osqp, 1):.1f} iterations each, "
        f"{sum(s.n_failed for s in st)} failed"
    )
    step = max(1, n // REFERENCE_CASES)
    ref_errs = [
        rel_err(F, reference_features(c))
        for c, F in list(zip(all_cases, project_F, strict=True))[::step]
    ]
    print(
        f"project vs OSQP eps 1e-9 polished reference, {len(ref_errs)} cases: "
        f"max_feature_rel_err {max(ref_errs):.2e}"
    )
    print(f"load average at end: {os.getloadavg()[0]:.2f} (wall times above are under this load)")
    cpu = {k: v[:, 1].sum() for k, v in med.items()}
    active = shares([r.stats for r in responses])[0]
    print(
        f"closed_loop eval_ms={cpu['mpc'] / n:.3f} "
        f"ratio_to_unconstrained={cpu['mpc'] / cpu['unc']:.3f} "
        f"speedup_vs_osqp_warm={cpu['osqp'] / cpu['mpc']:.1f} osqp_eps={config.eps:g} "
        f"constrained_share={active:.3f} max_feature_rel_err={max(max(errs), match_err):.2e}"
    )


if __name__ == "__main__":
    main()
