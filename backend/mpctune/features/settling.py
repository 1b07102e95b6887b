"""The settling band of a step response: the one definition the features and the plots share.

The settling time (:func:`mpctune.features.extract.raw_settling_times`) is the last exit of
the running-median deviation from a band of half-width ``params.band`` centred on the final
value ``y_ss`` (mean over the last ``tail_fraction`` of the window), and the steady-state
error is the dead-zoned distance of ``y_ss`` from the reference.  :func:`settling_bands`
returns exactly those numbers per output, so a plot that draws them shows the band the
feature measured, not a band around the reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from mpctune.errors import InvalidInputError
from mpctune.features.definitions import OUTPUTS, FeatureParams
from mpctune.features.measures import dead_zone, final_value, tail_length


@dataclass(frozen=True)
class SettlingBand:
    """The settling band of one normalised output (0 at the step, 1 = reference).

    Parameters
    ----------
    output : str
        ``"y1"`` (boost) or ``"y2"`` (EGR rate).
    centre : float
        Band centre = final value ``y_ss`` [normalised].
    half_width : float
        Band half-width [normalised] (``params.band``, 0.01 = 1 % of the step).
    tail_start : float
        Start of the tail whose mean is the final value [s].
    steady_state_error : float
        ``100·DZ(|1 − y_ss|)`` [% of the step], the feature of the same name.
    """

    output: str
    centre: float
    half_width: float
    tail_start: float
    steady_state_error: float


def settling_bands(
    t: ArrayLike, y_norm: ArrayLike, params: FeatureParams
) -> tuple[SettlingBand, ...]:
    """The settling band of each output of a normalised response.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times [s], increasing.
    y_norm : array_like, shape (n, m)
        Normalised outputs: boost and EGR rate (m = 2), or any m ≥ 1 columns (the
        synthesis fits one output at a time); columns past the named outputs are ``y<j+1>``.
    params : FeatureParams
        The feature set's parameters (band, tolerance, tail fraction).

    Returns
    -------
    tuple of SettlingBand
        One per output, in the order of :data:`~mpctune.features.OUTPUTS`.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 5.0, 251)
    >>> y = np.column_stack([0.9 * (1 - np.exp(-t / 0.3))] * 2)
    >>> b = settling_bands(t, y, FeatureParams())[0]
    >>> round(b.centre, 3), b.half_width, round(b.steady_state_error, 1)
    (0.9, 0.01, 10.0)
    """
    tt = np.asarray(t, dtype=np.float64)
    yy = np.asarray(y_norm, dtype=np.float64)
    if tt.ndim != 1 or yy.ndim != 2 or yy.shape[0] != tt.size or tt.size < 2 or yy.shape[1] < 1:
        raise InvalidInputError(f"t (n,) and y_norm (n, m) expected, got {tt.shape}, {yy.shape}")
    centre = final_value(yy, params.tail_fraction)
    sse = 100.0 * dead_zone(np.abs(1.0 - centre), params.tolerance)
    tail_start = float(tt[-tail_length(tt.size, params.tail_fraction)])
    return tuple(
        SettlingBand(
            output=OUTPUTS[j] if j < len(OUTPUTS) else f"y{j + 1}",
            centre=float(centre[j]),
            half_width=params.band,
            tail_start=tail_start,
            steady_state_error=float(sse[j]),
        )
        for j in range(yy.shape[1])
    )
