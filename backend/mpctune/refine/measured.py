"""A bench's uploaded step response, turned into what the service stores for grading.

The pipeline of docs/bench-protocol.md ("Uploading a result"):

1. **parse** the upload (:mod:`mpctune.refine.upload`: JSON, CSV or MATLAB v5) into one
   :class:`~mpctune.refine.upload.MeasuredSeries` in SI units, refusing anything malformed
   with an :class:`~mpctune.errors.InvalidInputError` that names the field;
2. **resample** it to the MPC's 20 ms grid (:func:`resample_to_grid`): each output sample is
   the mean of the bench samples of its interval (block averaging, which averages sensor
   noise down); each input sample the mean over the interval it is *held* (the zero-order
   hold of :class:`mpctune.sim.StepResponse`, so averaging keeps an MPC's sample-to-sample
   chatter instead of cancelling it);
3. **normalise** against the scenario's references, **denoise** and compute the features
   (:func:`measured_response`).

Why the denoising: at a realistic sensor noise (σ = 0.5 kPa on a 10 kPa step, 0.003 on a
0.03 EGR step, at 100 Hz) one 20 ms sample is still 3.5 % / 7 % of the step away from the
truth, far outside the features' ±1 % settling band, so every response would read "not
settled", with over/undershoots of 5–20 % made of noise.  Block averaging or a linear
low-pass cannot fix this without also erasing the transient.  Total-variation denoising
(:func:`tv_denoise`) can: it replaces stretches the noise explains by their mean, so a
settled tail becomes flat, while moves far above the noise survive.  Its weight follows the
noise level (declared by the bench or estimated from the log), so a clean log is left
(almost) unchanged and gives the twin's features.

Measured at that noise (20 runs of region 5's default response, tests/refine): settling
times within 0.4 / 0.85 s (boost / EGR, median error < 0.2 s), steady-state errors
+0.4 / +1.0 % (at most 1.8 %), IAE within 0.05 s, no over/undershoot or failure made of
noise; without denoising every run reads "not settled" (7 s).  Limits: an excursion the
noise hides is flattened too (the boost's 8 % dip of 0.1 s reads 0), and output chatter is
seen through the logged inputs only (the inputs are not denoised: commands carry no sensor
noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mpctune.errors import InvalidInputError
from mpctune.features import EXTENDED, Failure, FeatureSet, step_features
from mpctune.refine.upload import _OUTPUT_SIGNALS, INPUT_SIGNALS, MeasuredSeries, _vector
from mpctune.sim.scenario import N_STEPS, TS

FloatArray = NDArray[np.float64]

#: Length of the logged step [s] (the scenario's 250 samples of 20 ms).
DURATION_S = N_STEPS * TS
#: Pre-step window whose mean estimates the start value y0 [s].
PRE_STEP_S = 0.1
#: Denoising weight in units of σ·√n (σ: noise of one grid sample, n: grid samples).
#: Measured on the spec's step at σ = (0.5 kPa, 0.003), 100 Hz: 1.0 leaves settling times up
#: to 2.8 s off, 1.5 shifts the EGR steady-state error by 1.4 % on average; 1.25 between.
TV_WEIGHT = 1.25


@dataclass(frozen=True, eq=False)
class MeasuredResponse:
    """A bench step response on the MPC's grid, normalised, with its features.

    Carries what a stored trajectory needs (``mpctune.store.TrajectoryIn``: ``t``,
    ``y_norm``, ``y_phys``, ``u``, ``reference``, ``y0``, ``feature_set``,
    ``feature_version``, ``features``).

    Attributes
    ----------
    t : ndarray, shape (251,)
        Grid times 0 … 5 s.
    y_phys : ndarray, shape (251, 2)
        Denoised outputs (p_im [Pa], F_egr [-]): ``y0 + y_norm · (reference − y0)``.
    y_norm : ndarray, shape (251, 2)
        Denoised normalised outputs, the ones the features were computed from.
    y_measured : ndarray, shape (251, 2)
        The resampled outputs before denoising (p_im [Pa], F_egr [-]).
    u : ndarray, shape (251, 3) or None
        Inputs (u_thr, u_egr, u_vgt) [% open], ``u[k]`` held over [t_k, t_k+1).
    reference, y0 : ndarray, shape (2,)
        The scenario's reference and the measured start value (p_im [Pa], F_egr [-]).
    y0_samples : int
        Bench samples averaged for ``y0`` (1: the log starts at the step).
    noise_std : ndarray, shape (2,)
        Sensor noise per bench sample used for denoising (p_im [Pa], F_egr [-]).
    features : ndarray, shape (l,)
        Feature values in the order of the feature set.
    feature_set : str
    feature_version : int
    failure : Failure or None
        Failure flags of the features (``None``: none).
    bench : str or None
    """

    t: FloatArray
    y_phys: FloatArray
    y_norm: FloatArray
    y_measured: FloatArray
    u: FloatArray | None
    reference: FloatArray
    y0: FloatArray
    y0_samples: int
    noise_std: FloatArray
    features: FloatArray
    feature_set: str
    feature_version: int
    failure: Failure | None
    bench: str | None


# --- resampling -------------------------------------------------------------------------


def _block_mean(t: FloatArray, x: FloatArray, starts: FloatArray, width: float) -> FloatArray:
    """Mean of the rows of ``x`` with ``t`` in [start, start + width) per start; an empty
    interval takes the last sample before it (or the first one)."""
    eps = 1e-6 * float(np.median(np.diff(t)))  # a sample on an edge belongs to the later block
    lo = np.searchsorted(t, starts - eps)
    hi = np.searchsorted(t, starts + width - eps)
    csum = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    count = (hi - lo)[:, None]
    held = x[np.clip(lo - 1, 0, t.size - 1)]
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (csum[hi] - csum[lo]) / count
    return np.asarray(np.where(count > 0, mean, held))


def _interp(grid: FloatArray, t: FloatArray, x: FloatArray) -> FloatArray:
    return np.column_stack([np.interp(grid, t, col) for col in x.T]).astype(np.float64)


def resample_to_grid(
    series: MeasuredSeries, duration_s: float = DURATION_S, dt: float = TS
) -> tuple[FloatArray, FloatArray, FloatArray | None]:
    """Resample a bench log to the grid ``k·dt``, k = 0 … duration_s/dt.

    Bench faster than (or as fast as) the grid: output k is the mean of the samples in
    [k·dt − dt/2, k·dt + dt/2) (at k = 0 only those the log has), input k the mean over
    [k·dt, (k + 1)·dt), the interval the MPC holds it.  Bench slower than the grid: linear
    interpolation of both.

    Parameters
    ----------
    series : MeasuredSeries
    duration_s : float
        Length of the step [s].
    dt : float
        Grid step [s] (the MPC's sample time).

    Returns
    -------
    t : ndarray, shape (N + 1,)
        Grid times [s].
    y : ndarray, shape (N + 1, 2)
        (p_im [Pa], F_egr [-]).
    u : ndarray, shape (N + 1, 3) or None
        Inputs [% open].

    Raises
    ------
    InvalidInputError
        The log does not cover [0, duration_s] (with half a bench sample of slack).

    Examples
    --------
    >>> s = MeasuredSeries(np.arange(-2, 503) * 0.01, np.full(505, 1.3e5), np.full(505, 0.1))
    >>> t, y, u = resample_to_grid(s)
    >>> t.shape, y.shape, u is None, float(y[-1, 0])
    ((251,), (251, 2), True, 130000.0)
    """
    t = series.t
    n = round(duration_s / dt)
    if n < 1 or abs(n * dt - duration_s) > 1e-9 * duration_s:
        raise InvalidInputError(f"duration_s {duration_s:g} is not a whole number of {dt:g} s")
    grid = np.arange(n + 1, dtype=np.float64) * dt
    slack = 0.5 * series.sample_time * (1.0 + 1e-6)
    if t[0] > slack or t[-1] < duration_s - slack:
        raise InvalidInputError(
            f"t: the log covers {t[0]:g} … {t[-1]:g} s, the step needs 0 … {duration_s:g} s"
        )
    y: FloatArray = np.column_stack([series.p_im, series.egr_rate])
    if series.sample_time > dt * (1.0 + 1e-9):
        u_grid = None if series.u is None else _interp(grid, t, series.u)
        return grid, _interp(grid, t, y), u_grid
    y_grid = _block_mean(t, y, grid - 0.5 * dt, dt)
    u_grid = None if series.u is None else _block_mean(t, series.u, grid, dt)
    return grid, y_grid, u_grid


# --- denoising --------------------------------------------------------------------------


def tv_denoise(y: FloatArray, weight: float) -> FloatArray:
    """Total-variation denoising ``argmin_x ½‖x − y‖² + weight·Σ|x_{k+1} − x_k|`` (exact).

    L. Condat's direct algorithm (IEEE Signal Processing Letters 20(11), 2013), O(n) in
    practice.  Flat where the data's wiggles are explained by ``weight``, follows moves far
    above it; ``weight = 0`` returns ``y``.

    Parameters
    ----------
    y : ndarray, shape (n,)
    weight : float
        ≥ 0, in the units of ``y`` (times samples).

    Examples
    --------
    >>> tv_denoise(np.array([0.0, 0.2, -0.1, 5.0, 5.1]), 0.5).round(3).tolist()
    [0.2, 0.2, 0.2, 4.8, 4.8]
    """
    y = np.asarray(y, dtype=np.float64)
    n, lam = y.size, float(weight)
    if lam <= 0.0 or n < 2:
        return y.copy()
    x = np.empty(n)
    k = k0 = k_lo = k_hi = 0
    v_lo, v_hi, u_lo, u_hi = y[0] - lam, y[0] + lam, lam, -lam
    while True:
        if k == n - 1:
            if u_lo < 0.0:  # a segment ending in a jump down: close it at v_lo
                x[k0 : k_lo + 1] = v_lo
                k = k0 = k_lo = k_lo + 1
                v_lo, u_lo, u_hi = y[k], lam, y[k] + lam - v_hi
            elif u_hi > 0.0:  # ... in a jump up
                x[k0 : k_hi + 1] = v_hi
                k = k0 = k_hi = k_hi + 1
                v_hi, u_hi, u_lo = y[k], -lam, y[k] - lam - v_lo
            else:
                x[k0:] = v_lo + u_lo / (k - k0 + 1)
                return x
            if k == n - 1:
                x[k] = v_lo + u_lo
                return x
        elif y[k + 1] + u_lo < v_lo - lam:
            x[k0 : k_lo + 1] = v_lo
            k = k0 = k_lo = k_hi = k_lo + 1
            v_lo, v_hi, u_lo, u_hi = y[k], y[k] + 2.0 * lam, lam, -lam
        elif y[k + 1] + u_hi > v_hi + lam:
            x[k0 : k_hi + 1] = v_hi
            k = k0 = k_lo = k_hi = k_hi + 1
            v_lo, v_hi, u_lo, u_hi = y[k] - 2.0 * lam, y[k], lam, -lam
        else:
            k += 1
            u_lo += y[k] - v_lo
            u_hi += y[k] - v_hi
            if u_lo >= lam:
                v_lo += (u_lo - lam) / (k - k0 + 1)
                u_lo, k_lo = lam, k
            if u_hi <= -lam:
                v_hi += (u_hi + lam) / (k - k0 + 1)
                u_hi, k_hi = -lam, k


def sample_noise(x: FloatArray) -> float:
    """Robust estimate of white noise σ on ``x`` (n,): MAD of the first differences / √2.

    A smooth signal barely moves from one bench sample to the next, so the differences are
    the noise's (variance 2σ²); the median ignores the few large moves of the transient.
    """
    d = np.diff(np.asarray(x, dtype=np.float64))
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def _noise_levels(series: MeasuredSeries) -> FloatArray:
    """Noise per bench sample (p_im [Pa], F_egr [-]): the declared one or the estimate,
    whichever is larger (a bench may understate it; a low-passed sensor hides it)."""
    declared = series.noise_std or {}
    return np.array(
        [
            max(sample_noise(x), float(declared.get(name, 0.0)))
            for name, x in zip(_OUTPUT_SIGNALS, (series.p_im, series.egr_rate), strict=True)
        ]
    )


def _denoise(y_norm: FloatArray, sigma: FloatArray) -> FloatArray:
    # weight c·σ·√n: white noise of n samples wanders about σ√n from its mean (Brownian
    # bridge), so a settled stretch is flattened while a step far above the noise is kept.
    weight = TV_WEIGHT * sigma * np.sqrt(y_norm.shape[0])
    return np.column_stack([tv_denoise(y_norm[:, j], weight[j]) for j in range(y_norm.shape[1])])


# --- the measured response --------------------------------------------------------------


def _pair(name: str, value: object) -> FloatArray:
    arr = _vector(name, value)
    if arr.shape != (2,):
        raise InvalidInputError(f"{name}: must be (p_im [Pa], F_egr [-]), got shape {arr.shape}")
    return arr


def _start_value(
    series: MeasuredSeries, first: FloatArray, pre_step_s: float
) -> tuple[FloatArray, int]:
    """Mean of the samples in [−pre_step_s, 0) if any, else the resampled value at 0."""
    pre = (series.t >= -pre_step_s) & (series.t < 0.0)
    if not np.any(pre):
        return first.copy(), 1
    y = np.column_stack([series.p_im[pre], series.egr_rate[pre]])
    return np.mean(y, axis=0), int(np.count_nonzero(pre))


def _check_start(y0: FloatArray, reference: FloatArray, start_reference: FloatArray) -> None:
    """The log must start near the scenario's start: its step 0.25 … 2 times the nominal, in
    the nominal's direction (a bench whose controller holds the start point with a steady
    offset still passes; one that starts beyond the reference does not)."""
    for j, name in enumerate(_OUTPUT_SIGNALS):
        nominal = reference[j] - start_reference[j]
        if nominal == 0.0:
            raise InvalidInputError(f"{name}: reference equals start_reference (no step)")
        ratio = (reference[j] - y0[j]) / nominal
        if not 0.25 <= ratio <= 2.0:
            raise InvalidInputError(
                f"{name}: the log starts at {y0[j]:.5g}, too far from the scenario's start "
                f"reference {start_reference[j]:.5g} (a step of {reference[j] - y0[j]:.4g} "
                f"instead of {nominal:.4g})"
            )


def measured_response(
    series: MeasuredSeries,
    *,
    reference: object,
    start_reference: object,
    duration_s: float = DURATION_S,
    feature_set: FeatureSet = EXTENDED,
    pre_step_s: float = PRE_STEP_S,
    denoise: bool = True,
) -> MeasuredResponse:
    """Resample, normalise, denoise and featurise a bench log.

    Parameters
    ----------
    series : MeasuredSeries
    reference, start_reference : array_like, shape (2,)
        The run request's ``scenario.reference`` and ``scenario.start_reference``
        (p_im [Pa], F_egr [-]).
    duration_s : float
        The scenario's duration [s].
    feature_set : FeatureSet
    pre_step_s : float
        Window before the step whose mean is y0 (when the log has samples there) [s].
    denoise : bool
        Total-variation denoise the normalised outputs before the features (module
        docstring); ``False`` uses the resampled outputs as they are.

    Returns
    -------
    MeasuredResponse

    Raises
    ------
    InvalidInputError
        The log does not cover the step, starts far from ``start_reference``, or lacks the
        inputs the feature set needs.
    """
    ref, start = _pair("reference", reference), _pair("start_reference", start_reference)
    t, y_measured, u = resample_to_grid(series, duration_s)
    y0, y0_samples = _start_value(series, y_measured[0], pre_step_s)
    _check_start(y0, ref, start)
    if feature_set.needs_inputs and u is None:
        raise InvalidInputError(
            f"the log has no inputs {INPUT_SIGNALS}, which feature set {feature_set.name} needs"
        )
    step = ref - y0
    noise = _noise_levels(series)
    per_block = max(1.0, TS / series.sample_time)  # bench samples averaged per grid sample
    y_norm = (y_measured - y0) / step
    if denoise:
        y_norm = _denoise(y_norm, noise / np.sqrt(per_block) / np.abs(step))
    features = step_features(t, y_norm, u=u, feature_set=feature_set)
    return MeasuredResponse(
        t=t,
        y_phys=y0 + y_norm * step,
        y_norm=y_norm,
        y_measured=y_measured,
        u=u,
        reference=ref,
        y0=y0,
        y0_samples=y0_samples,
        noise_std=noise,
        features=features.values,
        feature_set=feature_set.name,
        feature_version=feature_set.version,
        failure=features.failure,
        bench=series.bench,
    )
