"""Validated envelope of the parameter set, actuator bounds, and argument checks.

The checks raise :class:`~mpctune.errors.OutOfEnvelopeError` or
:class:`~mpctune.errors.InvalidInputError` naming the quantity, the value and the valid
range, so bad input never turns into a silent NaN further down.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from mpctune.errors import InvalidInputError, OutOfEnvelopeError

FloatArray = npt.NDArray[np.float64]

SPEED_RANGE: tuple[float, float] = (500.0, 2000.0)
"""Engine speed n_e [rpm] of the validated envelope."""
FUEL_RANGE: tuple[float, float] = (1.0, 250.0)
"""Injected fuel u_δ [mg/cycle/cylinder] of the validated envelope."""
ACTUATOR_RANGE: tuple[tuple[float, float], ...] = ((0.0, 100.0), (0.0, 100.0), (20.0, 100.0))
"""Physical range of (throttle, EGR, VGT) [% open] the model accepts."""

INPUT_LOWER: FloatArray = np.array([5.0, 0.0, 20.0])
"""Lower input bounds for the controller (throttle, EGR, VGT) [% open]."""
INPUT_UPPER: FloatArray = np.array([100.0, 80.0, 100.0])
"""Upper input bounds for the controller (throttle, EGR, VGT) [% open]; EGR area is flat
above 80 %."""
INPUT_LOWER.setflags(write=False)
INPUT_UPPER.setflags(write=False)

INPUT_NAMES: tuple[str, ...] = ("throttle u_thr [%]", "EGR valve u_egr [%]", "VGT u_vgt [%]")
STATE_NAMES: tuple[str, ...] = ("p_im [Pa]", "p_em [Pa]", "W_c [kg/s]", "F_egr [-]")
OUTPUT_NAMES: tuple[str, ...] = ("p_im [Pa]", "F_egr [-]")

_SLACK = 1e-9  # relative slack so that values computed at a bound are not refused


@njit(cache=True)
def _point_valid(x: FloatArray, u: FloatArray, theta: FloatArray) -> bool:
    """True if x, u, θ are finite, pressures positive and u, θ inside the envelope."""
    for v in x:
        if not np.isfinite(v):
            return False
    if x[0] <= 0.0 or x[1] <= 0.0:
        return False
    if not (SPEED_RANGE[0] <= theta[0] <= SPEED_RANGE[1]):
        return False
    if not (FUEL_RANGE[0] <= theta[1] <= FUEL_RANGE[1]):
        return False
    (t_lo, t_hi), (e_lo, e_hi), (v_lo, v_hi) = ACTUATOR_RANGE
    return bool(t_lo <= u[0] <= t_hi and e_lo <= u[1] <= e_hi and v_lo <= u[2] <= v_hi)


def check_point(x: object, u: object, theta: object) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Validated (x, u, θ) as float64 arrays: one compiled test, messages only on failure.

    Raises
    ------
    InvalidInputError, OutOfEnvelopeError
        As :func:`check_state`, :func:`check_inputs`, :func:`check_theta`.
    """
    xv = np.asarray(x, dtype=np.float64)
    uv = np.asarray(u, dtype=np.float64)
    tv = np.asarray(theta, dtype=np.float64)
    if xv.shape == (4,) and uv.shape == (3,) and tv.shape == (2,) and _point_valid(xv, uv, tv):
        return xv, uv, tv
    return check_state(x), check_inputs(u), check_theta(theta)


def as_vector(value: object, size: int, name: str) -> FloatArray:
    """``value`` as a finite float64 vector of length ``size``.

    Raises
    ------
    InvalidInputError
        Wrong shape, or any entry NaN or infinite.
    """
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (size,):
        raise InvalidInputError(f"{name} must have shape ({size},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _check_range(value: float, bounds: tuple[float, float], name: str) -> None:
    lo, hi = bounds
    slack = _SLACK * max(abs(lo), abs(hi), 1.0)
    if not lo - slack <= value <= hi + slack:
        raise OutOfEnvelopeError(
            f"{name} = {value:g} is outside the validated envelope [{lo:g}, {hi:g}]"
        )


def check_theta(theta: object) -> FloatArray:
    """Validate an operating point θ = (n_e [rpm], u_δ [mg/cycle]); returns it as an array."""
    arr = as_vector(theta, 2, "operating point theta=(n_e, u_delta)")
    _check_range(float(arr[0]), SPEED_RANGE, "engine speed n_e [rpm]")
    _check_range(float(arr[1]), FUEL_RANGE, "fuel u_delta [mg/cycle]")
    return arr


def check_inputs(u: object) -> FloatArray:
    """Validate actuator positions u = (throttle, EGR, VGT) [% open]; returns them."""
    arr = as_vector(u, 3, "inputs u=(u_thr, u_egr, u_vgt)")
    for value, bounds, name in zip(arr, ACTUATOR_RANGE, INPUT_NAMES, strict=True):
        _check_range(float(value), bounds, name)
    return arr


def check_state(x: object) -> FloatArray:
    """Validate a state x = (p_im, p_em, W_c, F_egr) (finite, positive pressures)."""
    arr = as_vector(x, 4, "state x=(p_im, p_em, W_c, F_egr)")
    if arr[0] <= 0.0 or arr[1] <= 0.0:
        raise InvalidInputError(f"manifold pressures must be positive [Pa], got {arr[:2]}")
    return arr


def check_batch(values: object, size: int, name: str) -> FloatArray:
    """``values`` as a finite float64 array of shape (n, size)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != size:
        raise InvalidInputError(f"{name} must have shape (n, {size}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} must be finite")
    return np.ascontiguousarray(arr)


def check_theta_batch(theta: FloatArray) -> None:
    """Refuse any row of a (n, 2) θ batch outside the envelope, naming the first offender."""
    for k, bounds, name in ((0, SPEED_RANGE, "n_e [rpm]"), (1, FUEL_RANGE, "u_delta [mg/cycle]")):
        col = theta[:, k]
        slack = _SLACK * max(abs(bounds[0]), abs(bounds[1]), 1.0)
        bad = np.flatnonzero((col < bounds[0] - slack) | (col > bounds[1] + slack))
        if bad.size:
            raise OutOfEnvelopeError(
                f"{name} = {col[bad[0]]:g} (row {bad[0]}) is outside the validated envelope "
                f"[{bounds[0]:g}, {bounds[1]:g}]"
            )


def check_inputs_batch(u: FloatArray) -> None:
    """Refuse any row of a (n, 3) input batch outside the actuator ranges."""
    for k, (bounds, name) in enumerate(zip(ACTUATOR_RANGE, INPUT_NAMES, strict=True)):
        col = u[:, k]
        bad = np.flatnonzero((col < bounds[0] - _SLACK * 100) | (col > bounds[1] + _SLACK * 100))
        if bad.size:
            raise OutOfEnvelopeError(
                f"{name} = {col[bad[0]]:g} (row {bad[0]}) is outside [{bounds[0]:g}, {bounds[1]:g}]"
            )
