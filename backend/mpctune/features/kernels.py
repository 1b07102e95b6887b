"""Compiled (numba) loops behind :mod:`mpctune.features.measures`.

The tuner extracts features of tens of thousands of responses, so the per-sample loops —
running median, soft settling time, lobe statistics — are compiled; their definitions are
documented on the wrappers in :mod:`mpctune.features.measures`.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@njit(cache=True)
def running_median_kernel(x: FloatArray, half: int) -> FloatArray:
    """Centred running median of a 1-D array over ``2·half + 1`` samples, mirrored ends."""
    n = x.shape[0]
    out = np.empty(n)
    buf = np.empty(2 * half + 1)
    for i in range(n):
        for k in range(-half, half + 1):
            j = i + k
            if j < 0:
                j = -j
            elif j > n - 1:
                j = 2 * (n - 1) - j
            # insertion sort as the window fills (a handful of samples: cheaper than sort())
            v = x[j]
            m = k + half
            while m > 0 and buf[m - 1] > v:
                buf[m] = buf[m - 1]
                m -= 1
            buf[m] = v
        out[i] = buf[half]
    return out


@njit(cache=True)
def _soft_value(t0: float, dt: float, d0: float, dd: float, s: float, lo: float, w: float) -> float:
    phi = (d0 + s * dd - lo) / w
    phi = min(max(phi, 0.0), 1.0)
    return (t0 + s * dt) * phi


@njit(cache=True)
def settling_time_kernel(t: FloatArray, d: FloatArray, band: float, width: float) -> float:
    """``max_t t·clip((d(t) − band + width)/width, 0, 1)`` on the linear interpolant."""
    lo = band - width
    best = 0.0
    for k in range(t.shape[0] - 1):
        t0, dt, d0, dd = t[k], t[k + 1] - t[k], d[k], d[k + 1] - d[k]
        if max(d0, d0 + dd) <= lo:
            continue  # no part of this segment reaches the soft edge
        best = max(best, _soft_value(t0, dt, d0, dd, 0.0, lo, width))
        best = max(best, _soft_value(t0, dt, d0, dd, 1.0, lo, width))
        if dd != 0.0:
            s_full = (band - d0) / dd
            if 0.0 < s_full < 1.0:
                best = max(best, _soft_value(t0, dt, d0, dd, s_full, lo, width))
            s_vertex = -(t0 * dd + (d0 - lo) * dt) / (2.0 * dt * dd)
            if 0.0 < s_vertex < 1.0:
                best = max(best, _soft_value(t0, dt, d0, dd, s_vertex, lo, width))
    return best


@njit(cache=True)
def lobe_amplitudes_kernel(e: FloatArray) -> FloatArray:
    """Largest ``|e|`` of each lobe (run between sign changes; zeros join the current run)."""
    n = e.shape[0]
    out = np.empty(n)
    count = 0
    current = abs(e[0]) if n > 0 else 0.0
    sign = np.sign(e[0]) if n > 0 else 0.0
    for i in range(1, n):
        s = np.sign(e[i])
        if s != 0.0 and sign != 0.0 and s != sign:
            out[count] = current
            count += 1
            current = 0.0
        if s != 0.0:
            sign = s
        current = max(current, abs(e[i]))
    if n > 0:
        out[count] = current
        count += 1
    return out[:count]
