"""Benchmark: what the offset-free observer buys, and costs, on each plant (default weights).

The offset-free MPC (``mpctune.mpc.offsetfree``) estimates a constant disturbance on each
measured state with a steady-state Kalman filter; its two variances set how fast the
estimate follows a mismatch.  This benchmark runs the 12 regions' step responses under the
default weights (P = Q = I, R = I) and under R = 0.3·I, without the observer and with a
range of variances, on three plants: the design model, the higher-fidelity plant (slower
turbo, actuator dynamics: little steady offset) and ``airpath4-lag-slow`` (perturbed
parameters: large steady offsets).  Figures: the median over regions of a simulated
calibrator's hidden cost c (``balanced``; its grade is 10·exp(−c)) and the number of
responses with a hard failure flag (oscillating, stalled, chattering).

Last line: ``offset_free c_design=<off>/<on> c_hifi=<off>/<on> c_perturbed=<off>/<on>``
(default weights; "on" is the option's default variances).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from mpctune.expert import CALIBRATORS
from mpctune.features import response_features
from mpctune.mpc import OffsetFree, Weights
from mpctune.plant import default_regions
from mpctune.sim import step_response

PLANTS = ("airpath4", "wahlstrom", "airpath4-lag-slow")
VARIANCES = (None, (0.01, 0.01), (0.01, 0.003), (0.1, 0.01), (1.0, 0.01), (1.0, 0.001))
WEIGHTS = {
    "R=I": Weights.default(),
    "R=0.3I": Weights(np.eye(4), np.eye(4), 0.3 * np.eye(3)),
}


def scan(plant: str, option: OffsetFree | None, weights: Weights) -> tuple[float, int]:
    """Median hidden cost over the 12 regions and the count of hard failures."""
    cal = CALIBRATORS["balanced"]
    kwargs: dict[str, Any] = {} if option is None else {"offset_free": option}
    costs, failed = [], 0
    for region in default_regions():
        f = response_features(step_response(region, weights, plant=plant, **kwargs))
        costs.append(float(cal.hidden_cost(f.values)[0]))
        failed += int(f.failure is not None and f.failure.unacceptable)
    return float(np.median(costs)), failed


def main() -> None:
    t0 = time.perf_counter()
    headline: dict[str, tuple[float, float]] = {}
    for plant in PLANTS:
        for variances in VARIANCES:
            option = None if variances is None else OffsetFree(*variances)
            label = "off" if variances is None else f"state {variances[0]:g}, dist {variances[1]:g}"
            cells = []
            for name, w in WEIGHTS.items():
                c, failed = scan(plant, option, w)
                cells.append(f"{name}: median c={c:.2f} hard failures={failed}/12")
                if name == "R=I" and (variances is None or option == OffsetFree()):
                    off, on = headline.get(plant, (np.nan, np.nan))
                    headline[plant] = (c, on) if variances is None else (off, c)
            print(f"{plant:18s} {label:22s} " + " | ".join(cells), flush=True)
    load = os.getloadavg()
    print(
        f"wall {time.perf_counter() - t0:.0f} s; "
        f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}"
    )
    d, h, p = (headline[name] for name in PLANTS)
    print(
        f"offset_free c_design={d[0]:.2f}/{d[1]:.2f} c_hifi={h[0]:.2f}/{h[1]:.2f} "
        f"c_perturbed={p[0]:.2f}/{p[1]:.2f}"
    )


if __name__ == "__main__":
    main()
