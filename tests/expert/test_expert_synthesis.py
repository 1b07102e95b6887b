"""Synthetic responses reproduce the features they were built for."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune.errors import InvalidInputError
from mpctune.expert import (
    SYNTHESIS_TARGETS,
    random_targets,
    synthesize_response,
    synthetic_candidates,
)
from mpctune.features import EXTENDED, step_features


def measured(resp) -> np.ndarray:
    f = step_features(resp.t, resp.y_norm, u=resp.u, feature_set=EXTENDED)
    assert f.failure is None
    return np.array([f[n] for n in SYNTHESIS_TARGETS])


@pytest.mark.parametrize("seed", range(4))
def test_random_targets_are_reproduced_on_both_outputs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for targets in random_targets(rng, 6):
        resp = synthesize_response(targets, rng)
        want = np.array([targets[n] for n in SYNTHESIS_TARGETS])
        assert_allclose(measured(resp), want, atol=1e-6)
        assert resp.targets == targets
        assert_allclose(resp.features.values[:8], want[:8], atol=1e-6)
        assert resp.y_norm.shape == (251, 2) and resp.u.shape == (251, 3)


def test_corner_targets() -> None:
    rng = np.random.default_rng(0)
    clean = dict.fromkeys(SYNTHESIS_TARGETS, 0.0)
    cases = [
        {**clean, "y1_settling_time": 0.25, "y2_settling_time": 4.0},
        {**clean, "y1_settling_time": 3.9, "y1_overshoot": 60.0, "y2_settling_time": 0.5},
        {
            **clean,
            "y1_settling_time": 1.0,
            "y1_undershoot": 80.0,
            "y1_steady_state_error": 20.0,
            "y2_settling_time": 2.0,
            "y2_undershoot": 0.1,  # inside the noise tolerance: needs the inverse dead zone
            "y2_overshoot": 0.3,
            "u_egr_effort": 40.0,
        },
    ]
    for targets in cases:
        resp = synthesize_response(targets, rng)
        assert_allclose(measured(resp), [targets[n] for n in SYNTHESIS_TARGETS], atol=1e-6)


def test_vector_targets_unpacking_and_shape() -> None:
    rng = np.random.default_rng(1)
    vec = [10.0, 5.0, 1.5, 2.0, 30.0, 0.0, 2.0, 0.0]  # the paper's 8, efforts default 0
    resp = synthesize_response(vec, rng)
    t, y = resp
    assert t.shape == (251,) and y.shape == (251, 2)
    assert_allclose(y[0], 0.0, atol=1e-12)
    f = measured(resp)
    assert_allclose(f[:8], vec, atol=1e-6)
    assert_allclose(f[8:], 0.0, atol=1e-12)
    # The offset makes the final value 1 ± 2 %.
    assert_allclose(abs(np.mean(y[-20:, 0]) - 1.0), 0.02, atol=1e-9)


def test_out_of_range_or_unreachable_targets_are_refused() -> None:
    rng = np.random.default_rng(0)
    base = dict.fromkeys(SYNTHESIS_TARGETS, 0.0) | {"y1_settling_time": 1, "y2_settling_time": 1}
    with pytest.raises(InvalidInputError, match="outside"):
        synthesize_response({**base, "y1_overshoot": 500.0}, rng)
    with pytest.raises(InvalidInputError, match="cannot synthesise"):
        synthesize_response({**base, "y1_iae": 1.0}, rng)
    with pytest.raises(InvalidInputError, match="missing"):
        synthesize_response({"y1_settling_time": 1.0}, rng)
    with pytest.raises(InvalidInputError):
        synthesize_response([1.0, 2.0], rng)


def test_synthetic_candidates_are_reproducible() -> None:
    a = synthetic_candidates(3, np.random.default_rng(5))
    b = synthetic_candidates(3, np.random.default_rng(5))
    for ra, rb in zip(a, b, strict=True):
        assert_allclose(ra.y_norm, rb.y_norm, rtol=0, atol=0)
        assert_allclose(ra.features.values, rb.features.values, rtol=0, atol=0)


def test_inputs_move_about_a_given_level_inside_the_bounds() -> None:
    rng = np.random.default_rng(3)
    targets = dict.fromkeys(SYNTHESIS_TARGETS, 0.0) | {
        "y1_settling_time": 1.0,
        "y2_settling_time": 1.5,
        "y1_steady_state_error": 8.0,
        "u_thr_effort": 4.0,
        "u_vgt_effort": 10.0,
    }
    resp = synthesize_response(targets, rng, u_centre=[99.0, 40.0, 35.0])  # throttle near 100
    assert resp.features.failure is None
    assert_allclose(resp.u[-1], [95.0, 40.0, 35.0])
    assert np.all(resp.u[:, 0] <= 98.0 + 1e-9) and np.all(resp.u[:, 2] >= 22.0 - 1e-9)
    assert_allclose(measured(resp), [targets[n] for n in SYNTHESIS_TARGETS], atol=1e-6)
    with pytest.raises(InvalidInputError):
        synthesize_response(targets, rng, u_centre=[1.0, 2.0])
    with pytest.raises(InvalidInputError, match="needs more than"):  # 3 % of room, 300 % travel
        synthesize_response(targets | {"u_thr_effort": 30.0}, rng, u_centre=[99.0, 40.0, 35.0])
