"""Failure detection for step responses: not settled, oscillating, stalled.

Rules (per normalised output, parameters from :class:`~mpctune.features.FeatureParams`;
``T`` is the window length, the *tail* its last ``tail_fraction``):

- **not settled** — the settling time lies inside the tail (the output still leaves the
  band while its final value is being measured), or the output drifts over the tail: the
  mean of the tail's last third differs from that of its first third by more than half the
  band (a slow creep that stays within the band only because the band follows it).
- **oscillating** — in the second half of the window at least ``oscillation_lobes``
  half-periods of the running median (``median_window``) of ``y − y_ss`` exceed the band and
  the last of them is at least half as large as the first (sustained or weakly damped); or
  an input shows the same pattern with lobes above 2 % open about its final value (a limit
  cycle, e.g. between its bounds).
- **chattering** — sustained sample-scale alternation that a running median hides: in the
  second half of the window an input reverses direction at least ``CHATTER_REVERSALS``
  times with moves of at least ``CHATTER_INPUT_STEP`` % open each way (both outputs are
  flagged: the engine would see it on both), or an output itself does so with moves of at
  least ``CHATTER_OUTPUT_STEP`` (5 % of the step: sensor noise of a settled response makes
  no such moves).  Activity that dies out in the first half (a transient) is not chatter.
  Controllers whose input weight sits near its floor do this on a plant with actuator delays; the
  feature values are unchanged by the flag (it is a verdict, read by the tuner and the
  validation).
- **stalled** — a false equilibrium: over the tail an actuator stays within
  ``pin_tolerance`` of one of its bounds, the output is stationary (its range over the
  tail is at most the band half-width) and its final value is more than ``stall_error``
  from the reference.  Needs the inputs; without them no stall is reported.

How failures make features score badly is documented in :mod:`mpctune.features.extract`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mpctune.features.definitions import INPUTS, OUTPUTS, FeatureParams
from mpctune.features.measures import lobe_amplitudes, running_median, tail_length
from mpctune.plant.envelope import INPUT_LOWER, INPUT_UPPER

FloatArray = NDArray[np.float64]

#: Actuator bounds of the spec [% open], (throttle, EGR, VGT), the plant's; overridable per call.
DEFAULT_INPUT_LOWER = INPUT_LOWER
DEFAULT_INPUT_UPPER = INPUT_UPPER
_INPUT_OSCILLATION_AMPLITUDE = 2.0  # % open
#: Direction reversals over the window from which a signal counts as chattering (4 periods).
CHATTER_REVERSALS = 8
#: Smallest input move [% open] that counts towards chattering.
CHATTER_INPUT_STEP = 0.25
#: Smallest output move (fraction of the step) that counts towards chattering.
CHATTER_OUTPUT_STEP = 0.05


@dataclass(frozen=True)
class Failure:
    """Failure flags of one response, per output (boost, EGR rate).

    Parameters
    ----------
    not_settled, oscillating, stalled : tuple of bool, shape (m,)
        Flags per output (see the module docstring for the rules).
    pinned_inputs : tuple of str
        Inputs found pinned at a bound over the tail (``"u_egr"`` ...).
    chattering : tuple of bool, shape (m,) or ()
        Chattering flag per output (empty: not checked).
    """

    not_settled: tuple[bool, ...]
    oscillating: tuple[bool, ...]
    stalled: tuple[bool, ...]
    pinned_inputs: tuple[str, ...] = ()
    chattering: tuple[bool, ...] = ()

    @property
    def flags(self) -> tuple[str, ...]:
        """Flat labels such as ``("y1:not_settled", "y2:stalled")``."""
        out: list[str] = []
        for kind in ("not_settled", "oscillating", "stalled", "chattering"):
            for name, flag in zip(OUTPUTS, getattr(self, kind), strict=False):
                if flag:
                    out.append(f"{name}:{kind}")
        return tuple(out)

    @property
    def any(self) -> bool:
        """True when any flag is set."""
        return bool(self.flags)

    def output_failed(self, j: int) -> bool:
        """Whether output ``j`` (0 boost, 1 EGR rate) has any flag."""
        chatter = bool(self.chattering) and self.chattering[j]
        return self.not_settled[j] or self.oscillating[j] or self.stalled[j] or chatter

    @property
    def unacceptable(self) -> bool:
        """Whether no calibrator would accept it: oscillating, stalled or chattering."""
        return any(self.oscillating) or any(self.stalled) or any(self.chattering)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "flags": list(self.flags),
            "not_settled": list(self.not_settled),
            "oscillating": list(self.oscillating),
            "stalled": list(self.stalled),
            "chattering": list(self.chattering),
            "pinned_inputs": list(self.pinned_inputs),
        }


def tail_drift(y: FloatArray, tail: int) -> FloatArray:
    """|mean of the tail's last third − mean of its first third| of each column of ``y``."""
    third = max(1, tail // 3)
    last = y[-tail:]
    return np.asarray(np.abs(np.mean(last[-third:], axis=0) - np.mean(last[:third], axis=0)))


def sustained_oscillation(
    t: FloatArray, e: FloatArray, threshold: float, min_lobes: int, window: int
) -> bool:
    """Whether ``e`` has ≥ ``min_lobes`` weakly damped lobes above ``threshold`` late on.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Times [s].
    e : ndarray, shape (n,)
        Deviation from the final value.
    threshold : float
        Lobe amplitude that counts.
    min_lobes : int
        Number of such lobes needed in the second half of the window.
    window : int
        Running-median window [samples] applied first, so noise makes no lobes.
    """
    late = t >= 0.5 * (t[0] + t[-1])
    amplitudes = lobe_amplitudes(running_median(e, window)[late])
    big = amplitudes[amplitudes > threshold]
    return bool(big.size >= min_lobes and big[-1] >= 0.5 * big[0])


def direction_reversals(x: FloatArray, min_step: float) -> NDArray[np.int64]:
    """Per column of ``x`` (n, k): how often it reverses direction with moves ≥ ``min_step``.

    Moves smaller than ``min_step`` are ignored, so a reversal is counted between two
    consecutive significant moves of opposite sign (noise below the step makes none).

    Examples
    --------
    >>> direction_reversals(np.array([[0.0], [1.0], [0.0], [1.0], [1.01]]), 0.5).tolist()
    [2]
    """
    dx = np.diff(np.asarray(x, dtype=np.float64), axis=0)
    out = np.zeros(dx.shape[1], dtype=np.int64)
    for j in range(dx.shape[1]):
        moves = np.sign(dx[np.abs(dx[:, j]) >= min_step, j])
        out[j] = int(np.count_nonzero(moves[1:] != moves[:-1]))
    return out


def chattering(y: FloatArray, u: FloatArray | None) -> tuple[bool, ...]:
    """Chattering flag per output of ``y`` (n, m) given the inputs ``u`` (n, 3) if known
    (the second half of the window; module docstring)."""
    late = y.shape[0] // 2
    own = direction_reversals(y[late:], CHATTER_OUTPUT_STEP) >= CHATTER_REVERSALS
    inputs = None if u is None else direction_reversals(u[late:], CHATTER_INPUT_STEP)
    if inputs is not None and np.any(inputs >= CHATTER_REVERSALS):
        own[:] = True
    return tuple(bool(c) for c in own)


def pinned_inputs(
    u: FloatArray, lower: FloatArray, upper: FloatArray, tail: int, tolerance: float
) -> tuple[str, ...]:
    """Inputs within ``tolerance`` [% open] of a bound over the last ``tail`` samples."""
    last = u[-tail:]
    at_lower = np.all(last <= lower + tolerance, axis=0)
    at_upper = np.all(last >= upper - tolerance, axis=0)
    return tuple(name for name, p in zip(INPUTS, at_lower | at_upper, strict=True) if p)


def detect_failure(
    t: FloatArray,
    y: FloatArray,
    y_final: FloatArray,
    settling: FloatArray,
    u: FloatArray | None,
    params: FeatureParams,
    *,
    input_lower: FloatArray = DEFAULT_INPUT_LOWER,
    input_upper: FloatArray = DEFAULT_INPUT_UPPER,
) -> Failure | None:
    """Flag the failures of a response (rules in the module docstring).

    Parameters
    ----------
    t : ndarray, shape (n,)
        Times [s] from the step.
    y : ndarray, shape (n, m)
        Normalised outputs.
    y_final : ndarray, shape (m,)
        Final values (mean over the tail).
    settling : ndarray, shape (m,)
        Soft settling times before any penalty [s].
    u : ndarray, shape (n, 3), optional
        Inputs [% open].
    params : FeatureParams
        Definition parameters.
    input_lower, input_upper : ndarray, shape (3,)
        Actuator bounds [% open].

    Returns
    -------
    Failure or None
        ``None`` when nothing failed.
    """
    tail = tail_length(t.size, params.tail_fraction)
    t_tail = t[-tail]
    m = y.shape[1]
    drift = tail_drift(y, tail)
    not_settled = tuple(
        bool(settling[j] > t_tail or drift[j] > 0.5 * params.band) for j in range(m)
    )
    lobes_needed, window = params.oscillation_lobes, params.median_window
    oscillating = [
        sustained_oscillation(t, y[:, j] - y_final[j], params.band, lobes_needed, window)
        for j in range(m)
    ]
    pinned: tuple[str, ...] = ()
    stalled = [False] * m
    if u is not None:
        u_final = np.mean(u[-tail:], axis=0)
        if any(
            sustained_oscillation(
                t, u[:, i] - u_final[i], _INPUT_OSCILLATION_AMPLITUDE, lobes_needed, 1
            )
            for i in range(u.shape[1])
        ):
            oscillating = [True] * m
        pinned = pinned_inputs(u, input_lower, input_upper, tail, params.pin_tolerance)
        if pinned:
            span = np.ptp(y[-tail:], axis=0)
            away = np.abs(1.0 - y_final) > params.stall_error
            stalled = [bool(span[j] <= params.band and away[j]) for j in range(m)]
    chatter = chattering(y, u)
    failure = Failure(not_settled, tuple(oscillating), tuple(stalled), pinned, chatter)
    return failure if failure.any else None
