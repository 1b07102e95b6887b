"""Benchmark of AirPath4's right-hand side and step kernel.

Prints as its last line ``plant rhs_us=<median µs per RHS evaluation through
AirPath4.rhs> batch_rhs_us=<median µs per state of AirPath4.rhs_batch on 256 states>``.
Lines before give the compiled kernels' cost for closed loops (``rhs_kernel`` and
``step_kernel`` at T_s = 20 ms, called from compiled code) and the same figures in wall-clock
time.  The headline uses CPU time of this process (``time.process_time``): the machine's two
cores are shared, and CPU time is the cost of an evaluation however busy the machine is.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from numba import njit

from mpctune.plant import AirPath4, default_regions
from mpctune.plant.airpath4 import rhs_kernel, step_kernel
from mpctune.plant.parameters import FloatArray

REPEATS = 15
N_CALLS = 2000
BATCH = 256


@njit(cache=True)
def _step_loop(x: FloatArray, u: FloatArray, theta: FloatArray, p: FloatArray, n: int) -> float:
    """n closed-loop-like steps of 20 ms from x with a small input wobble (compiled)."""
    ws = np.zeros(1)
    xs = x.copy()
    uu = u.copy()
    for k in range(n):
        uu[2] = u[2] + (0.5 if k % 2 == 0 else -0.5)
        xs = step_kernel(xs, uu, theta, 0.02, p, ws)
    return float(xs[0])


def _median_us(fn: Callable[[], object], n_calls: int, clock: Callable[[], float]) -> float:
    times = []
    for _ in range(REPEATS):
        start = clock()
        for _ in range(n_calls):
            fn()
        times.append((clock() - start) / n_calls * 1e6)
    return float(np.median(times))


def _batch(rng: np.random.Generator) -> tuple[FloatArray, FloatArray, FloatArray]:
    """256 perturbed states/inputs spread over the 12 regions (like a tuning batch)."""
    regions = default_regions()
    picks = rng.integers(0, len(regions), BATCH)
    X = np.array([regions[k].x_ss for k in picks]) * (1 + 0.03 * rng.standard_normal((BATCH, 4)))
    U = np.array([regions[k].u_ss for k in picks]) + 3 * rng.standard_normal((BATCH, 3))
    Theta = np.array([regions[k].theta for k in picks])
    return X, np.clip(U, 20, 80), Theta


def main() -> None:
    plant = AirPath4()
    region = default_regions()[5]
    x, u, theta = region.x_ss, region.u_ss, region.theta
    X, U, Theta = _batch(np.random.default_rng(0))
    out = np.empty(4)
    vec = plant.vector
    plant.rhs(x, u, theta)
    plant.rhs_batch(X, U, Theta)
    _step_loop(x, u, theta, vec, 2)
    results = {}
    for name, clock in (("cpu", time.process_time), ("wall", time.perf_counter)):
        results[name] = (
            _median_us(lambda: plant.rhs(x, u, theta), N_CALLS, clock),
            _median_us(lambda: plant.rhs_batch(X, U, Theta), 50, clock) / BATCH,
            _median_us(lambda: rhs_kernel(x, u, theta, vec, 0.0, out), N_CALLS, clock),
            _median_us(lambda: _step_loop(x, u, theta, vec, 250), 20, clock) / 250,
        )
    for name, (rhs_us, batch_us, kernel_us, step_us) in results.items():
        print(
            f"[{name}] rhs_kernel from Python (cold root) {kernel_us:.2f} us; "
            f"step_kernel 20 ms from compiled code {step_us:.2f} us; "
            f"AirPath4.rhs {rhs_us:.2f} us; rhs_batch {batch_us:.3f} us/state"
        )
    rhs_us, batch_us, _, _ = results["cpu"]
    print(f"plant rhs_us={rhs_us:.2f} batch_rhs_us={batch_us:.3f}")


if __name__ == "__main__":
    main()
