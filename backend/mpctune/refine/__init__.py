"""Engine-in-the-loop refinement of controller sets on a test bench (docs/bench-protocol.md).

Public API:

- the knobs a refinement moves and its trust region (:mod:`mpctune.tuning.knobs`):
  :data:`KNOB_NAMES`, :func:`apply_knobs`, :func:`calmer`, :class:`TrustRegion`;
- what the bench's answers teach and what to run next (:mod:`mpctune.refine.update`):
  :class:`Evidence`, :class:`GapModel`, :func:`comparison_delta`, :func:`choose_next`,
  :class:`Choice`, :func:`beats_incumbent`;
- run requests (:mod:`mpctune.refine.requests`): :func:`run_request_controller`,
  :func:`region_from_request`, :class:`RunRequest`, :class:`RequestRegion`;
- the simulated bench (:mod:`mpctune.refine.benchsim`): :class:`BenchPlant`,
  :class:`BenchLog`, :func:`offset_plant`;
- the uploaded measurements, parsed (:mod:`mpctune.refine.upload`): :func:`parse_upload`
  (:func:`parse_json`, :func:`parse_csv`, :func:`parse_mat`), :class:`MeasuredSeries`;
- and processed (:mod:`mpctune.refine.measured`): :func:`resample_to_grid`,
  :func:`measured_response`, :class:`MeasuredResponse`.
"""

from mpctune.refine.benchsim import BenchLog, BenchPlant, offset_plant
from mpctune.refine.measured import MeasuredResponse, measured_response, resample_to_grid
from mpctune.refine.requests import (
    RequestRegion,
    RunRequest,
    region_from_request,
    run_request_controller,
)
from mpctune.refine.update import (
    Choice,
    Evidence,
    GapModel,
    beats_incumbent,
    choose_next,
    comparison_delta,
)
from mpctune.refine.upload import MeasuredSeries, parse_csv, parse_json, parse_mat, parse_upload
from mpctune.tuning.knobs import KNOB_NAMES, TrustRegion, apply_knobs, calmer

__all__ = [
    "KNOB_NAMES",
    "BenchLog",
    "BenchPlant",
    "Choice",
    "Evidence",
    "GapModel",
    "MeasuredResponse",
    "MeasuredSeries",
    "RequestRegion",
    "RunRequest",
    "TrustRegion",
    "apply_knobs",
    "beats_incumbent",
    "calmer",
    "choose_next",
    "comparison_delta",
    "measured_response",
    "offset_plant",
    "parse_csv",
    "parse_json",
    "parse_mat",
    "parse_upload",
    "region_from_request",
    "resample_to_grid",
    "run_request_controller",
]
