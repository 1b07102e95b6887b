"""Step-response measures of one normalised output, continuous in the data.

A normalised output ``y`` goes from 0 (its value at the step, ``y(0)``) toward 1 (the
reference).  Every measure is a continuous function of the samples, so a small change of the
response (e.g. of the tuning that produced it) gives a small change of the measure:

- the final value ``y_ss`` is the mean over the last ``tail_fraction`` of the window;
- over- and undershoot are extremes of the samples passed through :func:`dead_zone`;
- the settling time is taken on the piecewise-linear interpolant of | running median of
  (y − y_ss) | with a soft band edge (:func:`settling_time`), so band crossings are
  interpolated between samples and a lobe grazing the band enters gradually.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from mpctune.features.kernels import (
    lobe_amplitudes_kernel,
    running_median_kernel,
    settling_time_kernel,
)

FloatArray = NDArray[np.float64]


def dead_zone(value: FloatArray | float, tolerance: float) -> FloatArray:
    """Continuous noise dead zone: 0 below ``tolerance``, identity above ``2·tolerance``.

    Parameters
    ----------
    value : float or ndarray
        Raw excursion (fraction of the step); negative values give 0.
    tolerance : float
        Noise tolerance (fraction of the step).

    Returns
    -------
    ndarray
        ``0`` for ``v ≤ tol``, ``2(v − tol)`` for ``tol < v < 2 tol``, ``v`` for ``v ≥ 2 tol``.

    Examples
    --------
    >>> float(dead_zone(0.001, 0.002)), float(dead_zone(0.003, 0.002)), float(dead_zone(0.1, 0.002))
    (0.0, 0.002, 0.1)
    """
    v = np.asarray(value, dtype=np.float64)
    return np.where(v >= 2.0 * tolerance, v, 2.0 * np.clip(v - tolerance, 0.0, None))


def inverse_dead_zone(value: FloatArray | float, tolerance: float) -> FloatArray:
    """Raw excursion whose :func:`dead_zone` is ``value`` (0 for 0; used for synthesis)."""
    v = np.asarray(value, dtype=np.float64)
    return np.where(v >= 2.0 * tolerance, v, np.where(v > 0.0, tolerance + 0.5 * v, 0.0))


def tail_length(n_samples: int, tail_fraction: float) -> int:
    """Number of samples at the end of the window that define the final value (≥ 1)."""
    return max(1, round(tail_fraction * (n_samples - 1)))


def final_value(y: FloatArray, tail_fraction: float) -> FloatArray:
    """Final (steady-state) value: mean of the last ``tail_fraction`` of the samples.

    Parameters
    ----------
    y : ndarray, shape (n,) or (n, m)
        Normalised output(s).

    Returns
    -------
    ndarray, shape () or (m,)
    """
    k = tail_length(y.shape[0], tail_fraction)
    return np.asarray(np.mean(y[-k:], axis=0), dtype=np.float64)


def running_median(x: FloatArray, window: int) -> FloatArray:
    """Centred running median over ``window`` samples along axis 0 (1-D or 2-D ``x``).

    The ends are mirrored (``x[1], x[2], …`` before ``x[0]``), so the last sample is
    the median of the last ``window // 2 + 1`` distinct samples, not of one noisy sample.
    """
    if window <= 1 or x.shape[0] < 2:
        return x
    half = min(window // 2, x.shape[0] - 1)
    if x.ndim == 1:
        return np.asarray(running_median_kernel(np.ascontiguousarray(x, np.float64), half))
    cols = [running_median_kernel(np.ascontiguousarray(c, np.float64), half) for c in x.T]
    return np.column_stack(cols)


def settling_time(t: FloatArray, deviation: FloatArray, band: float, width: float) -> float:
    """Soft last exit time from a band: ``max_t t·φ(d(t))`` on the linear interpolant.

    ``φ(d) = clip((d − band + width)/width, 0, 1)``: a deviation outside the band counts
    fully, one deeper than ``width`` inside it not at all.  For a deviation that falls
    through the band faster than ``width`` per elapsed time (``|d'| > width/t``, true of any
    reasonable approach), the result is exactly the interpolated crossing time of
    ``d = band``; a late lobe that just reaches the band raises the settling time
    continuously rather than by a jump.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s], increasing, ``t[0] = 0`` at the step.
    deviation : ndarray, shape (n,)
        Non-negative deviation from the final value (fraction of the step).
    band, width : float
        Band half-width and the width of its soft edge (fraction of the step).

    Returns
    -------
    float
        Settling time [s]; 0 when the deviation never leaves the band.
    """
    return float(
        settling_time_kernel(
            np.ascontiguousarray(t, np.float64),
            np.ascontiguousarray(deviation, np.float64),
            band,
            width,
        )
    )


def total_variation(u: FloatArray, scale: float) -> FloatArray:
    """Total variation ``Σ_k |u_{k+1} − u_k| / scale`` of each column of ``u`` (n, p)."""
    return np.asarray(np.sum(np.abs(np.diff(u, axis=0)), axis=0) / scale)


def integral_abs_error(t: FloatArray, y: FloatArray) -> FloatArray:
    """Trapezoidal ``∫ |1 − y| dt`` of each column of ``y`` (n, m) [normalised units × s]."""
    e = np.abs(1.0 - y)
    return np.asarray(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(t)[:, None], axis=0))


def lobe_amplitudes(e: FloatArray) -> FloatArray:
    """Largest ``|e|`` within each lobe (half-period between sign changes), in time order.

    Parameters
    ----------
    e : ndarray, shape (n,)
        Deviation from a centre value.

    Returns
    -------
    ndarray, shape (k,)
        One amplitude per lobe; samples exactly 0 belong to the lobe they interrupt.
    """
    return np.asarray(lobe_amplitudes_kernel(np.ascontiguousarray(e, np.float64)))
