"""Closed-loop simulation: the spec's step responses and drive-cycle runs.

Public API: :func:`step_response`, :func:`step_responses`, :class:`StepResponse`,
:func:`cycle_run`, :class:`CycleRun`, :class:`Tracking`, :func:`tracking_errors`, and the
scenario constants :data:`TS`, :data:`N_STEPS`, :data:`START_OFFSET`.
"""

import mpctune._numba_cache  # noqa: F401  (before any kernel is decorated: keys their caches)
from mpctune.sim.cycle import CycleRun, Tracking, cycle_run, tracking_errors
from mpctune.sim.scenario import N_STEPS, START_OFFSET, TS, normalise, start_point
from mpctune.sim.step import StepResponse, step_response, step_responses

__all__ = [
    "N_STEPS",
    "START_OFFSET",
    "TS",
    "CycleRun",
    "StepResponse",
    "Tracking",
    "cycle_run",
    "normalise",
    "start_point",
    "step_response",
    "step_responses",
    "tracking_errors",
]
