"""Step responses synthesised directly with chosen features.

Closed loops rarely reach some parts of feature space (e.g. a fast boost with a large
overshoot and no EGR dip); synthetic responses show them to a calibrator.  Each output is
built on the spec's grid (5 s, 20 ms) from three smooth pieces:

1. an undershoot dip ``−U·sin²(πt/t_u)`` on ``[0, t_u]`` (absent when U = 0);
2. a rise ``a·S(τ)`` to the peak ``a`` and a decay ``y_ss + (a − y_ss)(1 − S((τ − 1)/ρ))``
   to the final value, with ``S`` the smootherstep and ``τ = (t − t_u)/λ``;
3. a flat tail at ``y_ss = 1 ± E`` (the sign drawn at random).

The time scale ``λ`` and the peak ``a`` are solved for (Brent's method, alternately) so
that the features measured by :func:`mpctune.features.step_features` equal the targets; the
dead zone of the definitions is inverted for over/undershoot and steady-state error.
Inputs are synthesised too: a windowed sine burst on each actuator (about mid-range or a
given level) whose total variation is the target effort.  Every result is checked by measuring it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from mpctune.errors import ConvergenceError, InvalidInputError
from mpctune.features import (
    EFFORT_SCALE,
    EXTENDED,
    INPUTS,
    OUTPUTS,
    PAPER_8,
    FeatureParams,
    Features,
    step_features,
)
from mpctune.features.extract import raw_settling_times
from mpctune.features.failure import DEFAULT_INPUT_LOWER, DEFAULT_INPUT_UPPER
from mpctune.features.measures import inverse_dead_zone

FloatArray = NDArray[np.float64]

#: Features a synthetic response can be built for, in order (the paper's 8 + efforts).
SYNTHESIS_TARGETS: tuple[str, ...] = PAPER_8.names + tuple(f"{i}_effort" for i in INPUTS)

#: Ranges that :func:`random_targets` draws from and :func:`synthesize_response` accepts.
SYNTHESIS_RANGES: dict[str, tuple[float, float]] = {
    **{f"{o}_undershoot": (0.0, 80.0) for o in OUTPUTS},
    **{f"{o}_overshoot": (0.0, 60.0) for o in OUTPUTS},
    **{f"{o}_settling_time": (0.25, 4.0) for o in OUTPUTS},
    **{f"{o}_steady_state_error": (0.0, 20.0) for o in OUTPUTS},
    **{f"{i}_effort": (0.0, 40.0) for i in INPUTS},
}
_DEFAULT_GRID = np.linspace(0.0, 5.0, 251)
_U_MID = np.array([60.0, 40.0, 60.0])  # % open: mid-range, so bursts stay inside the bounds
_U_SWING = 30.0  # largest burst amplitude [% open]
_BOUND_MARGIN = 2.0  # % open kept between a burst and an actuator bound
_MIN_SWING = 3.0  # % open of room a burst always has (the centre is moved off the bounds)
_MATCH_TOL = 1e-7


@dataclass(frozen=True, eq=False)
class SyntheticResponse:
    """A synthesised response and the features it was built for.

    Unpacks as ``t, y_norm = response`` for callers that only need the series.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Times [s].
    y_norm : ndarray, shape (n, 2)
        Normalised boost and EGR rate.
    u : ndarray, shape (n, 3)
        Inputs [% open] whose total variation is the target effort.
    targets : dict of str → float
        The requested features (names of :data:`SYNTHESIS_TARGETS`).
    features : Features
        All :data:`~mpctune.features.EXTENDED` features as measured (they equal the targets).
    """

    t: FloatArray
    y_norm: FloatArray
    u: FloatArray
    targets: dict[str, float]
    features: Features

    def __iter__(self) -> Iterator[FloatArray]:
        return iter((self.t, self.y_norm))


def _smootherstep(s: FloatArray) -> FloatArray:
    s = np.clip(s, 0.0, 1.0)
    return np.asarray(s**3 * (10.0 + s * (6.0 * s - 15.0)))


@dataclass(frozen=True)
class _OutputShape:
    """Geometry of one synthetic output (see the module docstring)."""

    dip: float  # raw undershoot depth (fraction of the step)
    dip_end: float  # t_u [s]
    y_final: float
    decay_ratio: float  # ρ

    def series(self, t: FloatArray, lam: float, peak: float) -> FloatArray:
        y = np.zeros_like(t)
        if self.dip > 0.0:
            bump = np.sin(np.pi * np.clip(t / self.dip_end, 0.0, 1.0)) ** 2
            y -= self.dip * bump / np.max(bump)
        tau = (t - self.dip_end) / lam
        rise = peak * _smootherstep(tau)
        decay = self.y_final + (peak - self.y_final) * (
            1.0 - _smootherstep((tau - 1.0) / self.decay_ratio)
        )
        return np.asarray(np.where(tau <= 1.0, y + rise, decay))


def _target_vector(targets: Mapping[str, float] | ArrayLike) -> dict[str, float]:
    if isinstance(targets, Mapping):
        values = {n: float(targets.get(n, 0.0)) for n in SYNTHESIS_TARGETS}
        unknown = sorted(set(targets) - set(SYNTHESIS_TARGETS))
        if unknown:
            raise InvalidInputError(f"cannot synthesise features {unknown}")
        missing = [n for n in PAPER_8.names if n not in targets]
        if missing:
            raise InvalidInputError(f"missing targets {missing}")
    else:
        arr = np.asarray(targets, dtype=np.float64).ravel()
        if arr.size not in (PAPER_8.size, len(SYNTHESIS_TARGETS)):
            raise InvalidInputError(f"targets need 8 or 11 values, got {arr.size}")
        values = dict(zip(SYNTHESIS_TARGETS, np.pad(arr, (0, 11 - arr.size)), strict=True))
    for name, v in values.items():
        lo, hi = SYNTHESIS_RANGES[name]
        if not lo <= v <= hi:
            raise InvalidInputError(f"target {name} = {v} outside [{lo}, {hi}]")
    return values


def _solve_output(
    t: FloatArray, shape: _OutputShape, overshoot: float, settling: float, params: FeatureParams
) -> FloatArray:
    """Find (λ, peak) so that the measured settling time and overshoot hit the targets.

    A long settling time with an overshoot may need a shorter decay (smaller ρ) to fit the
    window before the tail; ρ is halved until the target is reachable.
    """
    ref = max(1.0, shape.y_final)
    peak = ref + overshoot if overshoot > 0.0 else shape.y_final
    t_flat = t[-1] * (1.0 - params.tail_fraction) - 0.05
    lam_lo = 2.0 * (t[1] - t[0])

    def settle_gap(lam: float, a: float) -> float:
        y = shape.series(t, lam, a)
        return float(raw_settling_times(t, y[:, None], params)[0]) - settling

    for _ in range(4):
        span = 1.0 + shape.decay_ratio if overshoot > 0.0 else 1.0
        lam_hi = (t_flat - shape.dip_end) / span
        if settle_gap(lam_lo, peak) > 0.0:
            break
        if settle_gap(lam_hi, peak) >= 0.0:
            return _fit_peak(t, shape, lam_lo, lam_hi, ref, overshoot, settle_gap)
        shape = replace(shape, decay_ratio=0.5 * shape.decay_ratio)
    raise InvalidInputError(f"settling time {settling:.3g} s is unreachable with these targets")


def _fit_peak(
    t: FloatArray,
    shape: _OutputShape,
    lam_lo: float,
    lam_hi: float,
    ref: float,
    overshoot: float,
    settle_gap: Callable[[float, float], float],
) -> FloatArray:
    """Alternate Brent solves for the time scale λ and the peak until both targets hold."""
    peak = ref + overshoot if overshoot > 0.0 else shape.y_final
    lam = lam_lo

    def peak_gap(a: float, lam_now: float) -> float:
        return float(np.max(shape.series(t, lam_now, a))) - (ref + overshoot)

    for _ in range(20):
        lam = brentq(settle_gap, lam_lo, lam_hi, args=(peak,), xtol=1e-13)
        if overshoot <= 0.0:
            break
        peak = brentq(peak_gap, ref, ref + 2.0 * overshoot + 0.1, args=(lam,), xtol=1e-14)
        if abs(settle_gap(lam, peak)) < 1e-10:
            break
    return shape.series(t, lam, peak)


def _burst(t: FloatArray, effort: float, swing: float, rng: np.random.Generator) -> FloatArray:
    """Windowed sine burst (zero after 2.4 s), total variation ``effort`` [10 % units],
    amplitude at most ``swing`` [% open] (more cycles when the effort needs them)."""
    if effort <= 0.0:
        return np.zeros_like(t)
    t_end = rng.uniform(1.2, 2.4)
    window = np.sin(np.pi * np.clip(t / t_end, 0.0, 1.0)) ** 2
    freq = rng.uniform(0.6, 1.5)
    f_max = 0.2 / float(t[1] - t[0])  # at least 5 samples per period
    while freq <= f_max:
        b = window * np.sin(2.0 * np.pi * freq * t)
        amplitude = EFFORT_SCALE * effort / np.sum(np.abs(np.diff(b)))
        if amplitude <= swing:
            return np.asarray(amplitude * b)
        freq *= 1.25
    raise InvalidInputError(
        f"effort {effort} needs more than ±{swing:.3g} % open about the input's centre"
    )


def _input_centre(u_centre: ArrayLike | None) -> tuple[FloatArray, FloatArray]:
    """Centre of the input bursts (moved off the bounds) and the swing each input has."""
    lower, upper = DEFAULT_INPUT_LOWER + _BOUND_MARGIN, DEFAULT_INPUT_UPPER - _BOUND_MARGIN
    centre = _U_MID if u_centre is None else np.asarray(u_centre, dtype=np.float64)
    if centre.shape != (len(INPUTS),) or not np.all(np.isfinite(centre)):
        raise InvalidInputError(f"u_centre must be 3 finite values, got {centre}")
    centre = np.clip(centre, lower + _MIN_SWING, upper - _MIN_SWING)
    swing = np.minimum(_U_SWING, np.minimum(centre - lower, upper - centre))
    return centre, swing


def synthesize_response(
    targets: Mapping[str, float] | ArrayLike,
    rng: np.random.Generator,
    *,
    t: ArrayLike | None = None,
    params: FeatureParams | None = None,
    u_centre: ArrayLike | None = None,
) -> SyntheticResponse:
    """A response pair (boost, EGR rate) whose measured features equal ``targets``.

    Parameters
    ----------
    targets : mapping or array_like
        Feature values by name (the paper's 8 required, efforts default 0), or a vector in
        :data:`SYNTHESIS_TARGETS` order (8 or 11 values); ranges in :data:`SYNTHESIS_RANGES`.
    rng : numpy.random.Generator
        Draws the shape details (dip length, decay ratio, sign of the offset, input bursts).
    t : array_like, shape (n,), optional
        Uniform time grid [s] (default the spec's 0–5 s at 20 ms).
    params : FeatureParams, optional
        Definition parameters (default those of :data:`~mpctune.features.EXTENDED`).
    u_centre : array_like, shape (3,), optional
        Input level the bursts move about [% open] (e.g. a region's steady-state inputs;
        default mid-range); moved to at least 5 % open inside the actuator bounds, and the
        bursts keep 2 % open from them, which limits the effort near a bound.

    Returns
    -------
    SyntheticResponse

    Raises
    ------
    InvalidInputError
        Targets out of range or jointly unreachable (e.g. a settling time shorter than the
        undershoot dip).
    ConvergenceError
        The measured features miss the targets (should not happen within the ranges).

    Examples
    --------
    >>> import numpy as np
    >>> targets = {"y1_undershoot": 12.0, "y1_overshoot": 5.0, "y1_settling_time": 1.5,
    ...            "y1_steady_state_error": 0.0, "y2_undershoot": 40.0, "y2_overshoot": 0.0,
    ...            "y2_settling_time": 2.5, "y2_steady_state_error": 3.0, "u_vgt_effort": 2.0}
    >>> resp = synthesize_response(targets, np.random.default_rng(0))
    >>> round(resp.features["y2_undershoot"], 6), round(resp.features["y1_settling_time"], 6)
    (40.0, 1.5)
    >>> t, y_norm = resp
    >>> y_norm.shape
    (251, 2)
    """
    values = _target_vector(targets)
    grid = _DEFAULT_GRID if t is None else np.asarray(t, dtype=np.float64)
    p = params or EXTENDED.params
    ys = []
    for out in OUTPUTS:
        ts = values[f"{out}_settling_time"]
        err = float(inverse_dead_zone(values[f"{out}_steady_state_error"] / 100.0, p.tolerance))
        shape = _OutputShape(
            dip=float(inverse_dead_zone(values[f"{out}_undershoot"] / 100.0, p.tolerance)),
            dip_end=float(np.clip(rng.uniform(0.15, 0.3) * ts, 0.08, 0.5)),
            y_final=1.0 + err * rng.choice([-1.0, 1.0]),
            decay_ratio=float(rng.uniform(1.2, 2.5)),
        )
        over = float(inverse_dead_zone(values[f"{out}_overshoot"] / 100.0, p.tolerance))
        ys.append(_solve_output(grid, shape, over, ts, p))
    y_norm = np.column_stack(ys)
    centre, swing = _input_centre(u_centre)
    bursts = [_burst(grid, values[f"{n}_effort"], swing[i], rng) for i, n in enumerate(INPUTS)]
    u = centre + np.column_stack(bursts)
    measured = step_features(grid, y_norm, u=u, feature_set=EXTENDED)
    got = np.array([measured[n] for n in SYNTHESIS_TARGETS])
    want = np.array([values[n] for n in SYNTHESIS_TARGETS])
    if measured.failure is not None or not np.allclose(got, want, rtol=0.0, atol=1e-6):
        worst = SYNTHESIS_TARGETS[int(np.argmax(np.abs(got - want)))]
        raise ConvergenceError(f"synthetic response misses its target {worst}")
    return SyntheticResponse(grid, y_norm, u, values, measured)


def random_targets(
    rng: np.random.Generator,
    n: int,
    *,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    p_zero: float = 0.3,
) -> list[dict[str, float]]:
    """Draw ``n`` target sets uniformly within ``ranges`` (default :data:`SYNTHESIS_RANGES`).

    Over/undershoot and steady-state error are exactly 0 with probability ``p_zero`` each,
    as in many real responses.
    """
    r = {**SYNTHESIS_RANGES, **(ranges or {})}
    draws = []
    for _ in range(n):
        d = {name: float(rng.uniform(*r[name])) for name in SYNTHESIS_TARGETS}
        for name in d:
            if not name.endswith(("settling_time", "effort")) and rng.random() < p_zero:
                d[name] = 0.0
        draws.append(d)
    return draws


def synthetic_candidates(
    n: int,
    rng: np.random.Generator,
    *,
    ranges: Mapping[str, tuple[float, float]] | None = None,
    u_centre: ArrayLike | None = None,
) -> list[SyntheticResponse]:
    """``n`` synthetic responses with random targets; unreachable draws are redrawn.

    ``ranges`` overrides entries of :data:`SYNTHESIS_RANGES`; ``u_centre`` as in
    :func:`synthesize_response`.
    """
    out: list[SyntheticResponse] = []
    while len(out) < n:
        (targets,) = random_targets(rng, 1, ranges=ranges)
        try:
            out.append(synthesize_response(targets, rng, u_centre=u_centre))
        except (InvalidInputError, ConvergenceError):
            continue
    return out
