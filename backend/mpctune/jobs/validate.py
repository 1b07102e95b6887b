"""The ``validate`` job: a stored controller set over the EUDC on one of the two plants."""

from __future__ import annotations

from typing import Any

import numpy as np

from mpctune.jobs.controllers import weights_by_region
from mpctune.jobs.params import N_REGIONS, ValidateParams
from mpctune.jobs.progress import ProgressReporter
from mpctune.mpc import Weights
from mpctune.store import Store

JSON = dict[str, Any]
# The EUDC at 20 ms has 20 001 samples; the stored series keep at most this many (plots
# need no more; the tracking errors are computed on every sample).
MAX_STORED_SAMPLES = 4001


def _series(values: Any, stride: int) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).ravel()[::stride]]


def validate_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Run the drive cycle and attach the tracking series to the controller set.

    The stored validation holds ``t`` [s], ``boost``/``boost_ref`` (p_im [kPa]),
    ``egr``/``egr_ref`` (F_egr [-]), thinned to at most :data:`MAX_STORED_SAMPLES` samples,
    and the tracking errors over every 20 ms sample.

    Returns
    -------
    dict
        ``{"controller_set_id", "plant", "tracking"}`` (tracking: RMS and max errors).
    """
    params = ValidateParams.model_validate(args)
    controller = store.controller_sets.get(params.controller_set_id)
    from mpctune.sim import cycle_run  # after the cheap checks: it compiles the plant

    tuned = weights_by_region(controller.regions)
    # A set tuned for some regions only runs the default tuning elsewhere.
    weights = {i: tuned.get(i, Weights.default()) for i in range(N_REGIONS)}
    progress(0.05, f"EUDC on {params.plant}")
    run = cycle_run(weights, plant=params.plant)
    progress(0.9, "storing the cycle run")
    tracking = run.tracking.to_dict()
    k = max(1, -(-len(run.t) // MAX_STORED_SAMPLES))  # ceil: at most MAX_STORED_SAMPLES
    validation: JSON = {
        "plant": params.plant,
        "t": _series(run.t, k),
        "boost": _series(run.y[:, 0] / 1e3, k),
        "boost_ref": _series(run.reference[:, 0] / 1e3, k),
        "egr": _series(run.y[:, 1], k),
        "egr_ref": _series(run.reference[:, 1], k),
        "units": {"t": "s", "boost": "kPa", "egr": "-"},
        "tracking": tracking,
        "n_switches": run.n_switches,
        "default_regions": sorted(set(range(N_REGIONS)) - set(tuned)),
        "job_id": job_id,
    }
    store.controller_sets.set_validation(controller.id, validation)
    return {"controller_set_id": controller.id, "plant": params.plant, "tracking": tracking}
