"""Features of a step-response pair (boost, EGR rate), with failures flagged and penalised.

Definitions, per normalised output ``y`` (0 at the step, 1 = reference), with ``y_ss`` the
mean over the last ``tail_fraction`` of the window and ``DZ`` the noise dead zone
(:func:`~mpctune.features.measures.dead_zone`, width ``tolerance``):

===================== ====== ==========================================================
feature               unit   definition
===================== ====== ==========================================================
undershoot            %      ``100·DZ(−min y)``
overshoot             %      ``100·DZ(max y − max(1, y_ss))``
settling_time         s      soft last exit of ``|running median of (y − y_ss)|`` from
                             the ``band`` (1 %), interpolated; failure penalty below
steady_state_error    %      ``100·DZ(|1 − y_ss|)``
iae                   s      ``∫ |1 − y| dt`` over the window
u_*_effort            10 %   total variation ``Σ |Δu| / 10 %`` of each input
===================== ====== ==========================================================

Failures (:mod:`mpctune.features.failure`) score badly through the settling time, with
``T`` the window length, ``t_tail`` the start of the tail and ``P = failure_penalty``:

- an output that is not settled gets ``t_s + w·(T + P − t_s)`` with
  ``w = max(clip((t_s − t_tail)/(T − t_tail)), clip(2·drift/band − 1))`` (``drift`` as in
  the failure rule) — continuous, reaching ``T + P`` for a response still outside the band
  at the end or creeping by a full band over the tail;
- an oscillating or stalled output gets ``T + P``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpctune.errors import InvalidInputError
from mpctune.features.definitions import EXTENDED, INPUTS, OUTPUTS, FeatureParams, FeatureSet
from mpctune.features.failure import (
    DEFAULT_INPUT_LOWER,
    DEFAULT_INPUT_UPPER,
    Failure,
    detect_failure,
    tail_drift,
)
from mpctune.features.measures import (
    dead_zone,
    final_value,
    integral_abs_error,
    running_median,
    settling_time,
    tail_length,
    total_variation,
)
from mpctune.features.settling import settling_bands

FloatArray = NDArray[np.float64]
#: Scale of the inputs in the effort measure [% open per unit] (the MPC's input scaling).
EFFORT_SCALE = 10.0


class ResponseLike(Protocol):
    """What feature extraction needs of a response (e.g. ``mpctune.sim.StepResponse``)."""

    @property
    def t(self) -> FloatArray: ...

    @property
    def y_norm(self) -> FloatArray: ...

    @property
    def u(self) -> FloatArray | None: ...


@dataclass(frozen=True, eq=False)
class Features:
    """Feature values of one response.

    Parameters
    ----------
    values : ndarray, shape (l,)
        In the order of ``feature_set.names``, units as documented there.
    feature_set : FeatureSet
        The definitions used.
    failure : Failure or None
        Failure flags, ``None`` when the response did not fail.
    """

    values: FloatArray
    feature_set: FeatureSet
    failure: Failure | None = None

    def as_dict(self) -> dict[str, float]:
        """Mapping feature name → value."""
        return {n: float(v) for n, v in zip(self.feature_set.names, self.values, strict=True)}

    def __getitem__(self, name: str) -> float:
        return float(self.values[self.feature_set.index(name)])


def _as_series(
    t: ArrayLike, y_norm: ArrayLike, u: ArrayLike | None
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    tt = np.asarray(t, dtype=np.float64)
    yy = np.asarray(y_norm, dtype=np.float64)
    if tt.ndim != 1 or tt.size < 5:
        raise InvalidInputError(f"t must be 1-D with at least 5 samples, got shape {tt.shape}")
    if not np.all(np.diff(tt) > 0.0):
        raise InvalidInputError("t must be strictly increasing")
    if yy.shape != (tt.size, len(OUTPUTS)):
        raise InvalidInputError(f"y_norm must have shape ({tt.size}, 2), got {yy.shape}")
    uu = None if u is None else np.asarray(u, dtype=np.float64)
    if uu is not None and uu.shape != (tt.size, len(INPUTS)):
        raise InvalidInputError(f"u must have shape ({tt.size}, 3), got {uu.shape}")
    for name, arr in (("t", tt), ("y_norm", yy), ("u", uu)):
        if arr is not None and not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"{name} contains NaN or inf")
    return tt - tt[0], yy, uu


def raw_settling_times(t: FloatArray, y: FloatArray, params: FeatureParams) -> FloatArray:
    """Soft settling time of each output before failure penalties [s], shape (m,).

    Measured against :func:`~mpctune.features.settling.settling_bands` (centre = final
    value, half-width = ``params.band``), the band the grade page draws.
    """
    bands = settling_bands(t, y, params)
    y_ss = np.array([b.centre for b in bands])
    deviation = np.abs(running_median(y - y_ss, params.median_window))
    return np.array(
        [
            settling_time(t, deviation[:, j], b.half_width, params.tolerance)
            for j, b in enumerate(bands)
        ]
    )


def penalised_settling(
    t: FloatArray,
    y: FloatArray,
    settling: FloatArray,
    failure: Failure | None,
    params: FeatureParams,
) -> FloatArray:
    """Apply the failure penalty rule of the module docstring to the settling times."""
    T = float(t[-1])
    tail = tail_length(t.size, params.tail_fraction)
    t_tail = float(t[-tail])
    ceiling = T + params.failure_penalty
    w_late = np.clip((settling - t_tail) / (T - t_tail), 0.0, 1.0)
    w_drift = np.clip(2.0 * tail_drift(y, tail) / params.band - 1.0, 0.0, 1.0)
    w = np.maximum(w_late, w_drift)
    out = settling + w * (ceiling - settling)
    if failure is not None:
        for j in range(out.size):
            if failure.oscillating[j] or failure.stalled[j]:
                out[j] = ceiling
    return np.asarray(out)


def _output_measures(
    t: FloatArray, y: FloatArray, settling: FloatArray, params: FeatureParams
) -> dict[str, float]:
    bands = settling_bands(t, y, params)
    y_ss = np.array([b.centre for b in bands])
    tol = params.tolerance
    under = 100.0 * dead_zone(-np.min(y, axis=0), tol)
    over = 100.0 * dead_zone(np.max(y, axis=0) - np.maximum(1.0, y_ss), tol)
    sse = np.array([b.steady_state_error for b in bands])
    iae = integral_abs_error(t, y)
    values: dict[str, float] = {}
    for j, name in enumerate(OUTPUTS):
        values[f"{name}_undershoot"] = float(under[j])
        values[f"{name}_overshoot"] = float(over[j])
        values[f"{name}_settling_time"] = float(settling[j])
        values[f"{name}_steady_state_error"] = float(sse[j])
        values[f"{name}_iae"] = float(iae[j])
    return values


def step_features(
    t: ArrayLike,
    y_norm: ArrayLike,
    *,
    u: ArrayLike | None = None,
    feature_set: FeatureSet = EXTENDED,
    input_lower: ArrayLike = DEFAULT_INPUT_LOWER,
    input_upper: ArrayLike = DEFAULT_INPUT_UPPER,
) -> Features:
    """Features of a normalised step-response pair (definitions in the module docstring).

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], strictly increasing; the step is at ``t[0]``.
    y_norm : array_like, shape (n, 2)
        Normalised boost and EGR rate, ``(y − y(0))/(r − y(0))``.
    u : array_like, shape (n, 3), optional
        Inputs (throttle, EGR, VGT) [% open]; needed for effort features and stall detection.
    feature_set : FeatureSet
        Which features, in which order (default :data:`~mpctune.features.EXTENDED`).
    input_lower, input_upper : array_like, shape (3,)
        Actuator bounds [% open] for stall detection.

    Returns
    -------
    Features

    Raises
    ------
    InvalidInputError
        Malformed or non-finite series, or effort features requested without ``u``.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 5.0, 251)
    >>> y = np.column_stack([1 - np.exp(-t / 0.3)] * 2)
    >>> f = step_features(t, y, u=np.zeros((251, 3)))
    >>> round(f["y1_settling_time"], 2)  # τ·ln 100 = 1.382 s
    1.38
    """
    tt, yy, uu = _as_series(t, y_norm, u)
    if feature_set.needs_inputs and uu is None:
        raise InvalidInputError(f"feature set {feature_set.name} needs the inputs u")
    params = feature_set.params
    settling = raw_settling_times(tt, yy, params)
    failure = detect_failure(
        tt,
        yy,
        final_value(yy, params.tail_fraction),
        settling,
        uu,
        params,
        input_lower=np.asarray(input_lower, dtype=np.float64),
        input_upper=np.asarray(input_upper, dtype=np.float64),
    )
    penalised = penalised_settling(tt, yy, settling, failure, params)
    values = _output_measures(tt, yy, penalised, params)
    if uu is not None:
        effort = total_variation(uu, EFFORT_SCALE)
        values.update({f"{n}_effort": float(e) for n, e in zip(INPUTS, effort, strict=True)})
    return Features(
        values=np.array([values[n] for n in feature_set.names]),
        feature_set=feature_set,
        failure=failure,
    )


def series_features(
    t: ArrayLike,
    y: ArrayLike,
    reference: ArrayLike,
    *,
    y0: ArrayLike | None = None,
    u: ArrayLike | None = None,
    feature_set: FeatureSet = EXTENDED,
) -> Features:
    """Features of a physical (e.g. measured) step response: normalise, then extract.

    Parameters
    ----------
    t : array_like, shape (n,)
        Times [s]; the reference steps at ``t[0]``.
    y : array_like, shape (n, 2)
        Boost pressure [Pa] and EGR rate [-].
    reference : array_like, shape (2,)
        The reference after the step (same units).
    y0 : array_like, shape (2,), optional
        Outputs before the step (default ``y[0]``; pass a pre-step average for noisy data).
    u : array_like, shape (n, 3), optional
        Inputs [% open].
    feature_set : FeatureSet

    Raises
    ------
    InvalidInputError
        A reference equal to the start value (no step) or malformed series.
    """
    yy = np.asarray(y, dtype=np.float64)
    if yy.ndim != 2 or yy.shape[1] != len(OUTPUTS) or yy.shape[0] == 0:
        raise InvalidInputError(f"y must have shape (n, 2), got {yy.shape}")
    start = yy[0] if y0 is None else np.asarray(y0, dtype=np.float64)
    step = np.asarray(reference, dtype=np.float64) - start
    if step.shape != (len(OUTPUTS),) or np.any(np.abs(step) <= 1e-12 * (1 + np.abs(start))):
        raise InvalidInputError("reference must differ from the start value in both outputs")
    return step_features(t, (yy - start) / step, u=u, feature_set=feature_set)


def response_features(response: ResponseLike, feature_set: FeatureSet = EXTENDED) -> Features:
    """Features of a closed-loop response (``mpctune.sim.StepResponse`` or alike)."""
    return step_features(response.t, response.y_norm, u=response.u, feature_set=feature_set)


def feature_matrix(
    responses: Iterable[ResponseLike], feature_set: FeatureSet = EXTENDED
) -> FloatArray:
    """Feature matrix of several responses, shape (n, l), rows in the given order."""
    rows = [response_features(r, feature_set).values for r in responses]
    if not rows:
        return np.zeros((0, feature_set.size))
    return np.vstack(rows)


def features_from_mapping(values: Mapping[str, float], feature_set: FeatureSet) -> FloatArray:
    """Vector in ``feature_set`` order from a name → value mapping (all names required)."""
    missing = [n for n in feature_set.names if n not in values]
    if missing:
        raise InvalidInputError(f"missing features {missing}")
    return np.array([float(values[n]) for n in feature_set.names])
