"""The ``validate`` job: a stored controller set over the EUDC on one of the two plants."""

from __future__ import annotations

from typing import Any

import numpy as np

from mpctune.jobs.controllers import weights_by_region
from mpctune.jobs.params import ValidateParams
from mpctune.jobs.progress import ProgressReporter
from mpctune.store import Store

JSON = dict[str, Any]


def _series(values: Any) -> list[float]:
    return [float(v) for v in np.asarray(values, dtype=np.float64).ravel()]


def validate_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Run the drive cycle and attach the tracking series to the controller set.

    The stored validation holds ``t`` [s], ``boost``/``boost_ref`` (p_im [kPa]),
    ``egr``/``egr_ref`` (F_egr [-]) sampled every 20 ms, and the tracking errors.

    Returns
    -------
    dict
        ``{"controller_set_id", "plant", "tracking"}`` (tracking: RMS and max errors).
    """
    params = ValidateParams.model_validate(args)
    controller = store.controller_sets.get(params.controller_set_id)
    from mpctune.sim import cycle_run  # after the cheap checks: it compiles the plant

    weights = weights_by_region(controller.regions)
    progress(0.05, f"EUDC on {params.plant}")
    run = cycle_run(weights, plant=params.plant)
    progress(0.9, "storing the cycle run")
    tracking = run.tracking.to_dict()
    validation: JSON = {
        "plant": params.plant,
        "t": _series(run.t),
        "boost": _series(run.y[:, 0] / 1e3),
        "boost_ref": _series(run.reference[:, 0] / 1e3),
        "egr": _series(run.y[:, 1]),
        "egr_ref": _series(run.reference[:, 1]),
        "units": {"t": "s", "boost": "kPa", "egr": "-"},
        "tracking": tracking,
        "n_switches": run.n_switches,
        "job_id": job_id,
    }
    store.controller_sets.set_validation(controller.id, validation)
    return {"controller_set_id": controller.id, "plant": params.plant, "tracking": tracking}
