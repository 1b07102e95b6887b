"""The ``generate`` job: trajectories to grade, from closed-loop runs and from synthesis.

Closed-loop responses come from random tunings spread over the chosen regions and over
aggressiveness (:func:`mpctune.expert.closed_loop_candidates`); synthetic ones are built
directly with chosen features (:func:`mpctune.expert.synthetic_candidates`) and placed in a
region's physical step (start steady state → reference). Every trajectory is stored under
the key ``job<id>:<source>:<i>``, so a re-run after a crash returns the stored ids instead
of adding duplicates (the job's seed makes the re-run draw the same trajectories).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mpctune.jobs.params import GenerateParams
from mpctune.jobs.progress import ProgressReporter
from mpctune.store import Store, TrajectoryIn, TrajectorySource

JSON = dict[str, Any]


def _regions(params: GenerateParams) -> list[Any]:
    from mpctune.plant import default_regions

    regions = default_regions().regions
    indices = range(len(regions)) if params.regions is None else params.regions
    return [regions[i] for i in indices]


def _closed_loop(
    job_id: int, regions: list[Any], n: int, rng: np.random.Generator
) -> list[TrajectoryIn]:
    from mpctune.expert import closed_loop_candidates
    from mpctune.features import EXTENDED, response_features

    items = []
    for i, r in enumerate(closed_loop_candidates(regions, n, rng)):
        f = response_features(r, EXTENDED)
        items.append(
            TrajectoryIn(
                region=int(r.region_index),
                source=TrajectorySource.CLOSED_LOOP,
                t=r.t,
                y_norm=r.y_norm,
                y_phys=r.y,
                reference=r.reference,
                y0=r.y0,
                feature_set=EXTENDED.name,
                feature_version=EXTENDED.version,
                features=f.values,
                u=r.u,
                weights=r.weights.to_dict(),
                key=f"job{job_id}:closed_loop:{i}",
                job_id=job_id,
            )
        )
    return items


def _synthetic(
    job_id: int, regions: list[Any], n: int, rng: np.random.Generator
) -> list[TrajectoryIn]:
    from mpctune.expert import synthetic_candidates
    from mpctune.features import EXTENDED
    from mpctune.sim import start_point

    items = []
    for i, s in enumerate(synthetic_candidates(n, rng)):
        region = regions[i % len(regions)]
        y0 = np.asarray(start_point(region).y, dtype=np.float64)
        reference = np.asarray(region.reference, dtype=np.float64)
        y_norm = np.asarray(s.y_norm, dtype=np.float64)
        items.append(
            TrajectoryIn(
                region=int(region.index),
                source=TrajectorySource.SYNTHETIC,
                t=np.asarray(s.t, dtype=np.float64),
                y_norm=y_norm,
                y_phys=y0 + y_norm * (reference - y0),
                reference=reference,
                y0=y0,
                feature_set=EXTENDED.name,
                feature_version=EXTENDED.version,
                features=s.features.values,
                u=np.asarray(s.u, dtype=np.float64),
                key=f"job{job_id}:synthetic:{i}",
                job_id=job_id,
            )
        )
    return items


def generate_task(store: Store, job_id: int, args: JSON, progress: ProgressReporter) -> JSON:
    """Simulate and synthesise the trajectories and store them.

    Returns
    -------
    dict
        ``{"trajectories": n, "closed_loop": n_cl, "synthetic": n_syn}``.
    """
    params = GenerateParams.model_validate(args)
    rng = np.random.default_rng(np.random.SeedSequence(params.seed, spawn_key=(job_id,)))
    cl_rng, syn_rng = rng.spawn(2)
    regions = _regions(params)
    progress(0.0, f"simulating {params.n_closed_loop} closed-loop responses")
    closed = _closed_loop(job_id, regions, params.n_closed_loop, cl_rng)
    progress(0.6, f"synthesising {params.n_synthetic} responses")
    synthetic = _synthetic(job_id, regions, params.n_synthetic, syn_rng)
    progress(0.9, "storing")
    ids = store.trajectories.add_many([*closed, *synthetic])
    return {"trajectories": len(ids), "closed_loop": len(closed), "synthetic": len(synthetic)}
