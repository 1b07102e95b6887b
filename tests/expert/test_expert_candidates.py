"""Closed-loop candidates: tunings spread from sluggish to aggressive over regions."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose
from scipy.stats import spearmanr

from mpctune.expert import aggressiveness_levels, candidate_tunings, closed_loop_candidates
from mpctune.features import EXTENDED, feature_matrix
from mpctune.plant import default_regions


def test_levels_are_stratified() -> None:
    levels = aggressiveness_levels(20, np.random.default_rng(0))
    assert np.all((levels >= 0) & (levels < 1))
    assert_allclose(np.sort(np.floor(levels * 20)), np.arange(20))


def test_tunings_spread_over_regions_and_aggressiveness() -> None:
    regions = default_regions().regions
    chosen, weights, levels = candidate_tunings(regions, 48, np.random.default_rng(1))
    counts = np.bincount([r.index for r in chosen], minlength=12)
    assert np.all(counts == 4)
    r_size = np.array([np.log10(np.linalg.eigvalsh(w.R).mean()) for w in weights])
    assert spearmanr(levels, r_size).statistic < -0.8  # aggressive ⇒ small R
    assert min(np.linalg.eigvalsh(w.R)[0] for w in weights) >= 0.01 * (1 - 1e-9)


def test_closed_loop_candidates_keep_tuning_and_region() -> None:
    regions = default_regions().regions[:3]
    responses = closed_loop_candidates(regions, 9, np.random.default_rng(2))
    assert len(responses) == 9
    assert {r.region_index for r in responses} == {reg.index for reg in regions}
    F = feature_matrix(responses, EXTENDED)
    assert np.all(np.isfinite(F))
    chosen, weights, levels = candidate_tunings(regions, 9, np.random.default_rng(2))
    for resp, w, reg in zip(responses, weights, chosen, strict=True):
        assert resp.weights == w and resp.region_index == reg.index
    # Aggressive tunings move the actuators more than sluggish ones.
    effort = F[:, [EXTENDED.index(f"{i}_effort") for i in ("u_thr", "u_egr", "u_vgt")]].sum(1)
    assert spearmanr(levels, effort).statistic > 0.5
