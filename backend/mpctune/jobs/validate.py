"""The ``validate`` job: a stored controller set against the default weights on several plants.

For every plant of the job (default the design model and the higher-fidelity plant) and
every chosen region, the step responses of the tuned set, of the default weights
(:meth:`Weights.default`) and of the previous controller set (the newest earlier one, if
any) are simulated; each gets its features, failure flags and the grade the set's own cost
model predicts for it.  With ``eudc`` the tuned set and the default weights also run the
EUDC.  The figures, a verdict (:mod:`mpctune.jobs.verdict`) and the plot series are stored
as a new row of ``store.validations`` — every validation is kept.

Stored ``summary`` (small, listed by the API)::

    {"legacy": False, "plants": [...], "regions": [...], "eudc": bool,
     "cost_model_id": int | None, "previous_controller_set_id": int | None,
     "sim_options": {...}, "notes": [str],
     "features": {"set": "extended v1", "names": [...], "units": [...]},
     "per_plant": {plant: {
         "regions": {"<i>": {"tuned" | "default" | "previous":
             {"features": [...], "flags": [...], "grade": float | None, "error": str | None}}},
         "eudc": {"tuned": Tracking dict, "default": ..., "egr_rms_ratio": float | None,
                  "boost_rms_ratio": float | None, "n_switches": int} | None}},
     "verdict": {"fit_to_deploy", "reasons", "complete", "plant", "rule"}}

Stored ``series`` (plots): ``{"responses": {plant: {"<i>": {"t", "reference",
"<weight set>": {"y1", "y2", "y1_phys", "y2_phys"}}}}, "cycles": {plant: {"t", "boost_ref",
"egr_ref", "<weight set>": {"boost", "egr"}}}}`` with boost in kPa, EGR rate in [-].
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpctune.conventions import N_REGIONS
from mpctune.errors import InvalidInputError, MpctuneError, NotFoundError
from mpctune.jobs.controllers import weights_by_region
from mpctune.jobs.params import ValidateParams
from mpctune.jobs.progress import ProgressReporter
from mpctune.jobs.verdict import verdict
from mpctune.mpc import OffsetFree, Weights
from mpctune.store import ControllerSetRecord, Store

JSON = dict[str, Any]
# The EUDC at 20 ms has 20 001 samples; the stored series keep at most this many (plots
# need no more; the tracking errors are computed on every sample).
MAX_STORED_SAMPLES = 4001
#: Significant digits of stored plot samples (plots and exports need no more).
SERIES_DIGITS = 6


def sim_options(record: ControllerSetRecord) -> JSON:
    """Keyword arguments for every simulation of stored set ``record``.

    Every ``step_response`` / ``cycle_run`` of a stored set (and of the default weights it
    is compared with, so the baseline runs the same controller structure) takes
    ``**sim_options(record)``.  A set's provenance says how its MPC was built:
    ``{"controller": {"offset_free": bool, "offset_free_option": {...}}}`` (written by
    tune jobs); the result is ``{"offset_free": OffsetFree | None}``.
    """
    controller = record.provenance.get("controller") or {}
    if not controller.get("offset_free", False):
        return {"offset_free": None}
    option = controller.get("offset_free_option") or {}
    return {"offset_free": OffsetFree.from_dict(option)}


def options_json(options: JSON) -> JSON:
    """JSON form of :func:`sim_options` (for the stored summary)."""
    option = options.get("offset_free")
    return {"offset_free": None if option is None else option.to_dict()}


def _series(values: Any, stride: int = 1) -> list[float]:
    flat = np.asarray(values, dtype=np.float64).ravel()[::stride]
    return [float(f"{v:.{SERIES_DIGITS}g}") for v in flat.tolist()]


def _ratio(tuned: float, default: float) -> float | None:
    return float(tuned / default) if default > 0.0 else None


@dataclass(frozen=True)
class Grader:
    """Features, failure flags and predicted grade of a response under one cost model.

    Attributes
    ----------
    feature_set : FeatureSet
        The cost model's features (EXTENDED when there is no model).
    model : CostModel or None
        None when the set's cost model is unknown or gone: grades are then None.
    """

    feature_set: Any
    model: Any | None

    def assess(self, response: Any) -> JSON:
        """``{"features": [...], "flags": [...], "grade": float | None, "cost": float | None,
        "error": None}``: ``grade`` is the model's predicted grade, ``cost`` its learned cost
        (badness, lower is better; unlike the grade it keeps ordering responses beyond
        anything graded, which the engine's often are)."""
        from mpctune.features import response_features

        features = response_features(response, self.feature_set)
        flags = [] if features.failure is None else list(features.failure.flags)
        grade = cost = None
        if self.model is not None:
            grade = float(self.model.predict_grade(features.values[None, :])[0])
            cost = float(self.model.badness(features.values[None, :])[0])
        values = [float(v) for v in features.values]
        return {"features": values, "flags": flags, "grade": grade, "cost": cost, "error": None}

    def describe(self) -> JSON:
        """Name, feature names and units (stored once per validation)."""
        fs = self.feature_set
        return {"set": f"{fs.name} v{fs.version}", "names": list(fs.names), "units": list(fs.units)}


def grader_for(store: Store, record: ControllerSetRecord) -> tuple[Grader, int | None, list[str]]:
    """The set's cost model as a :class:`Grader` (loaded as the tune job's objective is)."""
    from mpctune.features import EXTENDED
    from mpctune.jobs.tune import objective_for

    cost_model_id = record.provenance.get("cost_model_id") or record.cost_model_id
    if cost_model_id is None:
        return Grader(EXTENDED, None), None, ["the set names no cost model: no predicted grades"]
    try:
        objective = objective_for(store, int(cost_model_id))
    except NotFoundError:
        note = f"cost model {cost_model_id} is gone: no predicted grades"
        return Grader(EXTENDED, None), int(cost_model_id), [note]
    return Grader(objective.feature_set, objective.model), int(cost_model_id), []


@dataclass(frozen=True)
class WeightSet:
    """One set of per-region weights under comparison (regions missing run the default)."""

    name: str
    weights: dict[int, Weights]
    options: JSON

    def of(self, region: int) -> Weights:
        """The weights of ``region``."""
        return self.weights.get(region, Weights.default())


def weight_sets(store: Store, record: ControllerSetRecord) -> tuple[list[WeightSet], JSON]:
    """Tuned, default and (if any) previous weights; and what is known of the previous set."""
    options = sim_options(record)
    sets = [
        WeightSet("tuned", weights_by_region(record.regions), options),
        WeightSet("default", {}, options),
    ]
    info: JSON = {"previous_controller_set_id": None, "notes": []}
    previous = store.controller_sets.previous(record.id)
    if previous is not None:
        info["previous_controller_set_id"] = previous.id
        try:
            sets.append(
                WeightSet("previous", weights_by_region(previous.regions), sim_options(previous))
            )
        except InvalidInputError as exc:  # an offset-free predecessor the sim cannot run
            info["notes"].append(f"previous set {previous.id} not compared: {exc}")
    return sets, info


def _step_series(response: Any) -> JSON:
    y, yn = np.asarray(response.y), np.asarray(response.y_norm)
    return {
        "y1": _series(yn[:, 0]),
        "y2": _series(yn[:, 1]),
        "y1_phys": _series(y[:, 0]),
        "y2_phys": _series(y[:, 1]),
    }


def region_comparison(
    region: Any, plant: str, sets: list[WeightSet], grader: Grader
) -> tuple[JSON, JSON]:
    """Step responses of every weight set in one region on one plant: (figures, series)."""
    from mpctune.sim import step_response

    figures: JSON = {}
    series: JSON = {}
    for ws in sets:
        try:
            response = step_response(region, ws.of(int(region.index)), plant=plant, **ws.options)
        except MpctuneError as exc:  # a diverging or infeasible loop is a finding, not a crash
            figures[ws.name] = {
                "features": None, "flags": [], "grade": None, "cost": None, "error": str(exc),
            }  # fmt: skip
            continue
        figures[ws.name] = grader.assess(response)
        series[ws.name] = _step_series(response)
        series.setdefault("t", _series(response.t))
        series.setdefault("reference", [float(v) for v in np.asarray(response.reference)])
    return figures, series


def _cycle_weights(ws: WeightSet) -> dict[int, Weights]:
    return {i: ws.of(i) for i in range(N_REGIONS)}


def eudc_comparison(plant: str, sets: list[WeightSet]) -> tuple[JSON, JSON]:
    """EUDC runs of the tuned set and the default weights on ``plant``: (figures, series)."""
    from mpctune.sim import cycle_run

    figures: JSON = {}
    series: JSON = {}
    for ws in sets[:2]:  # tuned and default
        try:
            run = cycle_run(_cycle_weights(ws), plant=plant, **ws.options)
        except MpctuneError as exc:
            figures[ws.name] = None
            figures[f"{ws.name}_error"] = str(exc)
            continue
        k = max(1, -(-len(run.t) // MAX_STORED_SAMPLES))  # ceil: at most MAX_STORED_SAMPLES
        figures[ws.name] = run.tracking.to_dict()
        figures.setdefault("n_switches", run.n_switches)
        series[ws.name] = {"boost": _series(run.y[:, 0] / 1e3, k), "egr": _series(run.y[:, 1], k)}
        series.setdefault("t", _series(run.t, k))
        series.setdefault("boost_ref", _series(run.reference[:, 0] / 1e3, k))
        series.setdefault("egr_ref", _series(run.reference[:, 1], k))
    tuned, default = figures.get("tuned"), figures.get("default")
    figures["egr_rms_ratio"] = figures["boost_rms_ratio"] = None
    if tuned is not None and default is not None:
        figures["egr_rms_ratio"] = _ratio(tuned["egr_rms"], default["egr_rms"])
        figures["boost_rms_ratio"] = _ratio(tuned["boost_rms_kpa"], default["boost_rms_kpa"])
    return figures, series


def _plan(params: ValidateParams) -> list[tuple[str, int | None]]:
    """Units of work in order: (plant, region) step comparisons, (plant, None) EUDC runs."""
    units: list[tuple[str, int | None]] = []
    for plant in params.plant_names():
        units.extend((plant, r) for r in params.region_indices())
        if params.eudc:
            units.append((plant, None))
    return units


def run_validation(
    store: Store,
    record: ControllerSetRecord,
    params: ValidateParams,
    progress: Callable[[float, str], None],
) -> tuple[JSON, JSON]:
    """Simulate, assess and judge: the (summary, series) of one validation."""
    from mpctune.plant import default_regions

    sets, info = weight_sets(store, record)
    grader, cost_model_id, notes = grader_for(store, record)
    regions = default_regions().regions
    per_plant: JSON = {p: {"regions": {}, "eudc": None} for p in params.plant_names()}
    series: JSON = {"responses": {p: {} for p in per_plant}, "cycles": {}}
    units = _plan(params)
    for done, (plant, region) in enumerate(units):
        what = "EUDC" if region is None else f"region {region}"
        progress(0.02 + 0.93 * done / len(units), f"{plant}: {what}")
        if region is None:
            per_plant[plant]["eudc"], series["cycles"][plant] = eudc_comparison(plant, sets)
        else:
            figures, plots = region_comparison(regions[region], plant, sets, grader)
            per_plant[plant]["regions"][str(region)] = figures
            series["responses"][plant][str(region)] = plots
    if not params.eudc:
        notes.append("EUDC not run (eudc: false)")
    summary: JSON = {
        "legacy": False,
        "plants": params.plant_names(),
        "regions": params.region_indices(),
        "eudc": params.eudc,
        "cost_model_id": cost_model_id,
        "previous_controller_set_id": info["previous_controller_set_id"],
        "weight_sets": [ws.name for ws in sets],
        "sim_options": options_json(sets[0].options),
        "notes": notes + info["notes"],
        "features": grader.describe(),
        "per_plant": per_plant,
        "verdict": verdict(per_plant, regions_complete=params.regions is None),
    }
    return summary, series


def validate_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Validate a controller set on its plants and store the validation (never overwritten).

    Returns
    -------
    dict
        ``{"controller_set_id", "validation_id", "plants", "fit_to_deploy", "reasons",
        "tracking": {plant: {"tuned", "default"}}}``.
    """
    params = ValidateParams.model_validate(args)
    record = store.controller_sets.get(params.controller_set_id)
    summary, series = run_validation(store, record, params, progress)
    progress(0.97, "storing the validation")
    stored = store.validations.add(
        record.id, plants=summary["plants"], summary=summary, series=series, job_id=job_id
    )
    return {
        "controller_set_id": record.id,
        "validation_id": stored.id,
        "plants": stored.plants,
        "fit_to_deploy": summary["verdict"]["fit_to_deploy"],
        "reasons": summary["verdict"]["reasons"],
        "tracking": {
            p: {k: (fig["eudc"] or {}).get(k) for k in ("tuned", "default")}
            for p, fig in summary["per_plant"].items()
        },
    }
