"""Controller-set entries ↔ MPC weights: the JSON format of ``store.controller_sets``.

An entry is ``{"region": int, "theta": [n_e rpm, u_delta mg/cycle/cyl], "P": 4×4,
"Q": 4×4, "R": 3×3 (nested lists), "eigenvalues": {"P", "Q", "R"}, "score_default",
"score_tuned"}``; see :class:`mpctune.store.ControllerSetRecord`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from mpctune.mpc import Weights

JSON = dict[str, Any]


def region_entry(
    region: int,
    theta: Sequence[float],
    weights: Weights,
    *,
    score_default: float | None,
    score_tuned: float | None,
) -> JSON:
    """The stored entry of one region's tuned weights.

    Parameters
    ----------
    region : int
        Region index 0..11.
    theta : sequence of float, length 2
        Operating point (n_e [rpm], u_δ [mg/cycle/cylinder]).
    weights : Weights
        The tuned P (4×4), Q (4×4), R (3×3).
    score_default, score_tuned : float or None
        Learned cost (badness) of the default and the tuned weights.
    """
    entry: JSON = {"region": int(region), "theta": [float(v) for v in theta]}
    entry.update(weights.to_dict())
    entry["eigenvalues"] = {
        name: np.linalg.eigvalsh(getattr(weights, name)).tolist() for name in ("P", "Q", "R")
    }
    entry["score_default"] = None if score_default is None else float(score_default)
    entry["score_tuned"] = None if score_tuned is None else float(score_tuned)
    return entry


def weights_by_region(entries: Sequence[JSON]) -> dict[int, Weights]:
    """``{region index: Weights}`` of a controller set's entries."""
    return {int(e["region"]): Weights.from_dict(e) for e in entries}
