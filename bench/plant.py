"""Benchmark of AirPath4's right-hand side.

Prints as its last line ``plant rhs_us=<median µs per RHS evaluation through
AirPath4.rhs> batch_rhs_us=<median µs per state of AirPath4.rhs_batch on 256 states>``, plus
the compiled kernels' per-call cost for closed loops (``rhs_kernel``, ``step_kernel`` at
T_s = 20 ms) on the lines before.
"""

from __future__ import annotations

import time

import numpy as np

from mpctune.plant import AirPath4, default_regions
from mpctune.plant.airpath4 import rhs_kernel, step_kernel

REPEATS = 15
N_CALLS = 2000
BATCH = 256


def _median_us(fn: object, n_calls: int) -> float:
    times = []
    for _ in range(REPEATS):
        start = time.process_time()
        for _ in range(n_calls):
            fn()  # type: ignore[operator]
        times.append((time.process_time() - start) / n_calls * 1e6)
    return float(np.median(times))


def main() -> None:
    plant = AirPath4()
    rng = np.random.default_rng(0)
    regions = default_regions()
    region = regions[5]
    x, u, theta = region.x_ss, region.u_ss, region.theta
    # A batch of perturbed states/inputs spread over all 12 regions (like a tuning batch).
    picks = rng.integers(0, len(regions), BATCH)
    X = np.array([regions[k].x_ss for k in picks]) * (1 + 0.03 * rng.standard_normal((BATCH, 4)))
    U = np.clip(
        np.array([regions[k].u_ss for k in picks]) + 3 * rng.standard_normal((BATCH, 3)), 20, 80
    )
    Theta = np.array([regions[k].theta for k in picks])
    out = np.empty(4)
    vec = plant.vector
    ws = np.zeros(1)
    plant.rhs(x, u, theta)
    plant.rhs_batch(X, U, Theta)
    step_kernel(x, u, theta, 0.02, vec, ws)

    rhs_us = _median_us(lambda: plant.rhs(x, u, theta), N_CALLS)
    kernel_us = _median_us(lambda: rhs_kernel(x, u, theta, vec, 0.0, out), N_CALLS)
    step_us = _median_us(lambda: step_kernel(x, u, theta, 0.02, vec, ws), N_CALLS)
    batch_us = _median_us(lambda: plant.rhs_batch(X, U, Theta), 50) / BATCH
    print(f"rhs_kernel cold-start call from Python: {kernel_us:.2f} us")
    print(f"step_kernel (20 ms, 2 RK4 sub-steps) call from Python: {step_us:.2f} us")
    print(f"plant rhs_us={rhs_us:.2f} batch_rhs_us={batch_us:.3f}")


if __name__ == "__main__":
    main()
