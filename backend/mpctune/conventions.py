"""The product's shared conventions: one home for the numbers every layer must agree on.

Each constant belongs to one concept (named below) but is read across the layers — the
numerical core, the store, the API, the jobs — so it lives here, in a module that imports
nothing, and the store and the API can read it without importing the numerical core (and
numba, torch with it).  The minimum label count of a training run is the labelling
service's (:mod:`mpctune.labelling`), not a convention.

Examples
--------
>>> N_REGIONS, (GRADE_MIN, GRADE_MAX), SPLIT_NAMES, SETTLING_BAND
(12, (0.0, 10.0), ('train', 'dev', 'test'), 0.01)
"""

from __future__ import annotations

from typing import Final

__all__ = ["GRADE_MAX", "GRADE_MIN", "N_REGIONS", "SETTLING_BAND", "SPLIT_NAMES"]

#: Operating regions of the switched MPC, indices 0..11: the plant's grid of
#: ``mpctune.plant.REGION_SPEEDS`` × ``REGION_FUELS`` (3 engine speeds × 4 fuel levels).
N_REGIONS: Final = 12

#: The grade scale of expert labels, higher is better (the cost model's badness is
#: ``GRADE_MAX − predicted grade``).
GRADE_MIN: Final = 0.0
GRADE_MAX: Final = 10.0

#: A cost model's label splits, in the order of their stored codes 0, 1, 2.
SPLIT_NAMES: Final = ("train", "dev", "test")

#: Half-width of the settling band around the final value, normalised: ±1 % of the step
#: (the features' settling time, the figures' band).
SETTLING_BAND: Final = 0.01
