"""Nominal actuator schedule u_nom(θ) of the plant spec *(ours)*."""

from __future__ import annotations

import numpy as np

from mpctune.plant.envelope import check_theta
from mpctune.plant.parameters import FloatArray

NOMINAL_THROTTLE = 90.0  # % open
NOMINAL_EGR = 40.0  # % open
NOMINAL_VGT_LOW_SPEED = 35.0  # % open at n_e ≤ 1000 rpm
NOMINAL_VGT_HIGH_SPEED = 55.0  # % open at n_e ≥ 1400 rpm
_VGT_RAMP = (1000.0, 1400.0)  # rpm over which the VGT position ramps linearly


def u_nominal(theta: object) -> FloatArray:
    """Nominal inputs (throttle, EGR, VGT) [% open] at θ = (n_e [rpm], u_δ [mg/cycle]).

    Throttle 90 %, EGR 40 %, VGT 35 % at n_e ≤ 1000 rpm and 55 % at n_e ≥ 1400 rpm, linear
    in between.

    Examples
    --------
    >>> u_nominal([1200, 80]).tolist()
    [90.0, 40.0, 45.0]
    """
    n_e = float(check_theta(theta)[0])
    lo, hi = _VGT_RAMP
    frac = min(max((n_e - lo) / (hi - lo), 0.0), 1.0)
    vgt = NOMINAL_VGT_LOW_SPEED + frac * (NOMINAL_VGT_HIGH_SPEED - NOMINAL_VGT_LOW_SPEED)
    return np.array([NOMINAL_THROTTLE, NOMINAL_EGR, vgt])
