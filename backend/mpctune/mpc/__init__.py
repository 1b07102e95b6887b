"""Switched-LTI model predictive control of the air path (condensed QP per region).

Public API: :class:`Weights`, :func:`random_weights`, :class:`WeightRanges`,
:data:`SCALING`, :class:`StateBounds`, :func:`spec_state_bounds`,
:class:`RegionController`, :class:`QPStats`, :class:`SwitchedMPC`, the offset-free option
:class:`OffsetFree` (:mod:`mpctune.mpc.offsetfree`), and the QP building
blocks :func:`build_condensed_qp`, :class:`CondensedQP`, :class:`OsqpQP`.
"""

import mpctune._numba_cache  # noqa: F401  (before any kernel is decorated: keys their caches)
from mpctune.mpc.condensed import CondensedQP, QPBounds, build_condensed_qp, qp_bounds
from mpctune.mpc.controller import QPStats, RegionController, RegionLike
from mpctune.mpc.offsetfree import DisturbanceObserver, OffsetFree, offset_free_design
from mpctune.mpc.osqp_qp import HIGH_ACCURACY, OsqpQP, OsqpSettings, OsqpSolution
from mpctune.mpc.scaling import SCALING, Scaling, StateBounds, spec_state_bounds
from mpctune.mpc.switched import SwitchedMPC
from mpctune.mpc.weights import N_PARAMETERS, WeightRanges, Weights, random_weights

__all__ = [
    "HIGH_ACCURACY",
    "N_PARAMETERS",
    "SCALING",
    "CondensedQP",
    "DisturbanceObserver",
    "OffsetFree",
    "OsqpQP",
    "OsqpSettings",
    "OsqpSolution",
    "QPBounds",
    "QPStats",
    "RegionController",
    "RegionLike",
    "Scaling",
    "StateBounds",
    "SwitchedMPC",
    "WeightRanges",
    "Weights",
    "build_condensed_qp",
    "offset_free_design",
    "qp_bounds",
    "random_weights",
    "spec_state_bounds",
]
