"""The simulated bench: run requests round-trip, the bench reproduces the twin's Python loop
without noise or offset, and its noise, seeds and parameter offset behave as stated."""

from __future__ import annotations

import copy
import json
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from mpctune.errors import InvalidInputError, WeightsError
from mpctune.mpc import RegionController, StateBounds, Weights, random_weights
from mpctune.plant import Region, default_regions
from mpctune.refine.benchsim import BenchPlant, offset_plant
from mpctune.refine.requests import region_from_request, run_request_controller
from mpctune.sim import START_OFFSET, start_point, step_response

QUIET = (0.0, 0.0)


@pytest.fixture(scope="module")
def region() -> Region:
    return default_regions()[5]


@pytest.fixture(scope="module")
def weights() -> Weights:
    return random_weights(np.random.default_rng(3))


@pytest.fixture(scope="module")
def request_body(region: Region, weights: Weights) -> dict[str, Any]:
    return run_request_controller(region, weights)


def test_request_is_json_and_names_the_run(region: Region, request_body: dict[str, Any]) -> None:
    text = json.dumps(request_body, allow_nan=False)  # plain lists, floats and nulls only
    body = json.loads(text)
    assert body["region"] == 5
    assert body["operating_point"] == {"engine_speed_rpm": 1400.0, "fuel_mg_per_cycle": 80.0}
    ctrl, scen = body["controller"], body["scenario"]
    assert ctrl["sample_time_s"] == 0.02 and ctrl["horizon"] == 20
    assert ctrl["input_bounds"] == {"lower": [5.0, 0.0, 20.0], "upper": [100.0, 80.0, 100.0]}
    assert ctrl["state_bounds"]["lower"][1:3] == [None, None]
    assert ctrl["state_bounds"]["upper"] == [None, 400.0e3, None, 0.6]
    assert scen["kind"] == "step" and scen["duration_s"] == pytest.approx(5.0)
    assert_allclose(scen["start_reference"], region.reference + START_OFFSET, rtol=1e-9)
    assert scen["start_inputs"] == start_point(region).u.tolist()


def test_request_round_trips(
    region: Region, weights: Weights, request_body: dict[str, Any]
) -> None:
    parsed = region_from_request(json.loads(json.dumps(request_body)))
    r = parsed.region
    assert r.index == region.index
    for name in ("theta", "reference", "x_ss", "u_ss"):
        assert_array_equal(getattr(r, name), getattr(region, name))
    for name in ("A", "B", "C", "D"):
        assert_array_equal(getattr(r.model, name), getattr(region.model, name))
    assert r.model.Ts == region.model.Ts
    assert parsed.weights == weights and parsed.horizon == 20
    assert_array_equal(parsed.state_bounds.lower[[1, 2]], [-np.inf, -np.inf])
    assert_array_equal(parsed.start_inputs, start_point(region).u)


def test_custom_state_bounds_and_horizon_round_trip(region: Region, weights: Weights) -> None:
    bounds = StateBounds(np.array([6.0e4, -np.inf, 0.0, 0.01]), np.array([3e5, 3.5e5, 1.0, 0.5]))
    parsed = region_from_request(
        run_request_controller(region, weights, horizon=12, state_bounds=bounds)
    )
    assert parsed.horizon == 12
    assert_array_equal(parsed.state_bounds.lower, bounds.lower)
    assert_array_equal(parsed.state_bounds.upper, bounds.upper)


def test_controller_from_the_request_makes_the_same_move(
    region: Region, weights: Weights, request_body: dict[str, Any]
) -> None:
    parsed = region_from_request(request_body)
    ours = parsed.controller()
    theirs = RegionController(region, weights).setup()
    rng = np.random.default_rng(0)
    for _ in range(5):  # from the start state and states around it (some saturate inputs)
        x = start_point(region).x + rng.normal(0.0, 1.0, 4) * np.array([5e3, 5e3, 0.01, 0.02])
        assert_array_equal(ours.make_step(x), theirs.make_step(x))


def _without(body: dict[str, Any], *path: str) -> dict[str, Any]:
    out = copy.deepcopy(body)
    node = out
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    return out


def _with(body: dict[str, Any], value: Any, *path: str) -> dict[str, Any]:
    out = copy.deepcopy(body)
    node = out
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    return out


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        (("controller", "model", "A"), None, "controller.model.A"),
        (("controller", "x_ss"), [1.0, 2.0, 3.0], "controller.x_ss"),
        (("controller", "u_ss"), [1.0, "a", 3.0], "controller.u_ss"),
        (("controller", "model", "B"), [[0.0] * 3] * 3, "controller.model.B"),
        (("controller", "state_bounds", "lower"), [None, None, 0.0], "state_bounds.lower"),
        (("controller", "input_bounds", "upper"), [100.0, 100.0, 100.0], "input_bounds.upper"),
        (("controller", "horizon"), 0, "controller.horizon"),
        (("controller", "sample_time_s"), -0.02, "controller.sample_time_s"),
        (("scenario", "kind"), "ramp", "scenario.kind"),
        (("scenario", "start_inputs"), [50.0, 50.0], "scenario.start_inputs"),
        (("operating_point", "engine_speed_rpm"), float("nan"), "operating_point"),
        (("region",), "five", "request.region"),
    ],
)
def test_malformed_request_names_the_field(
    request_body: dict[str, Any], path: tuple[str, ...], value: Any, field: str
) -> None:
    body = _without(request_body, *path) if value is None else _with(request_body, value, *path)
    with pytest.raises(InvalidInputError, match=field.replace(".", r"\.")):
        region_from_request(body)


def test_asymmetric_weights_are_refused(request_body: dict[str, Any]) -> None:
    q = np.eye(4)
    q[0, 1] = 0.5
    with pytest.raises(WeightsError, match="Q"):
        region_from_request(_with(request_body, q.tolist(), "controller", "Q"))


@pytest.mark.parametrize(("index", "sample_time"), [(5, 0.01), (0, 0.005), (11, 0.02)])
def test_quiet_nominal_bench_is_the_twins_python_loop(
    index: int, sample_time: float, weights: Weights
) -> None:
    region = default_regions()[index]
    body = BenchPlant(sample_time_s=sample_time, noise_std=QUIET, precondition_s=0.0).run(
        run_request_controller(region, weights), run_seed=7
    )
    ref = step_response(region, weights, plant="wahlstrom", compiled=False)
    every = round(0.02 / sample_time)
    sig = body["signals"]
    assert body["sample_time_s"] == sample_time and body["t0_s"] == 0.0
    assert len(sig["p_im"]) == 250 * every + 1
    assert body["noise_std"] == {"p_im": 0.0, "egr_rate": 0.0}
    # kPa and % scaled back: equal up to the rounding of the unit change and of the
    # sub-step clock (the plant integrates on the same 5 ms grid either way).
    assert_allclose(np.array(sig["p_im"])[::every] * 1e3, ref.y[:, 0], rtol=1e-12)
    assert_allclose(np.array(sig["egr_rate"])[::every] / 100.0, ref.y[:, 1], rtol=1e-12)
    u = np.column_stack([sig["u_th"], sig["u_egr"], sig["u_vgt"]])
    assert_allclose(u[::every], ref.u, rtol=1e-12, atol=1e-12)
    blocks = u[:-1].reshape(250, every, 3)  # between MPC samples the command is held
    assert_array_equal(blocks, np.repeat(blocks[:, :1], every, axis=1))


def test_noise_has_the_stated_statistics(request_body: dict[str, Any]) -> None:
    bench = BenchPlant(noise_std=(500.0, 0.003), seed=4)
    log = bench.simulate(request_body, run_seed=11)
    noise = log.y - log.y_true
    n = noise.shape[0]
    # Sample std of n = 501 normal draws: relative standard error ≈ 1/√(2n) ≈ 3 %.
    assert_allclose(noise.std(axis=0), [500.0, 0.003], rtol=0.12)
    assert np.all(np.abs(noise.mean(axis=0)) < 4.0 * np.array([500.0, 0.003]) / np.sqrt(n))
    lag1 = [np.corrcoef(noise[1:, j], noise[:-1, j])[0, 1] for j in range(2)]
    assert np.all(np.abs(lag1) < 0.15)  # white
    body = log.upload_body()
    assert body["noise_std"] == {"p_im": 0.5, "egr_rate": 0.3}
    assert body["units"]["p_im"] == "kPa" and body["units"]["egr_rate"] == "%"
    # By default the noise is in the log only: the commands are the quiet run's.
    quiet = BenchPlant(noise_std=QUIET, seed=4).simulate(request_body, run_seed=11)
    assert_allclose(log.u, quiet.u, rtol=1e-12, atol=1e-12)
    # With noisy feedback the MPC reads the noisy sensors: its commands differ.
    noisy = BenchPlant(noise_std=(500.0, 0.003), seed=4, noisy_feedback=True)
    assert np.max(np.abs(noisy.simulate(request_body, run_seed=11).u - quiet.u)) > 0.05


def test_same_seeds_same_log_other_seeds_other_noise(request_body: dict[str, Any]) -> None:
    bench = BenchPlant(seed=2)
    first = bench.run(request_body, run_seed=5)
    assert BenchPlant(seed=2).run(request_body, run_seed=5) == first
    assert bench.run(request_body, run_seed=6)["signals"] != first["signals"]
    assert BenchPlant(seed=3).run(request_body, run_seed=5)["signals"] != first["signals"]


def test_parameter_offset_changes_the_response(request_body: dict[str, Any]) -> None:
    nominal = BenchPlant(noise_std=QUIET).simulate(request_body, run_seed=0)
    offset = BenchPlant(noise_std=QUIET, parameter_offset=0.1, seed=1)
    spec = offset.spec()
    assert spec.base == "wahlstrom" and spec.name != "wahlstrom"
    assert_allclose([abs(f - 1.0) for _, f in spec.scale], 0.1, rtol=1e-9)
    assert len(spec.scale) == 7 and {f > 1.0 for _, f in spec.scale} == {True, False}
    assert "tau_tc" not in dict(spec.scale)  # no compressor-flow lag on this plant
    shifted = offset.simulate(request_body, run_seed=0)
    gap = np.max(np.abs(shifted.y_true - nominal.y_true), axis=0)
    assert gap[0] > 1.0e3 and gap[1] > 0.003  # > 1 kPa, > 0.3 % EGR somewhere
    assert offset_plant("wahlstrom", 0.0, seed=1).name == "wahlstrom"


@pytest.mark.parametrize("compiled", [False, True])
def test_a_held_start_is_the_twins_preconditioned_scenario(compiled: bool) -> None:
    """The bench's hold at the start point is the product's ``precondition_s`` scenario."""
    region = default_regions()[7]
    spec = offset_plant("wahlstrom", 0.1, seed=0)
    bench = BenchPlant(noise_std=QUIET, parameter_offset=0.1, seed=0, sample_time_s=0.02)
    request = run_request_controller(region, Weights.default(), precondition_s=3.0)
    log = bench.simulate(request, run_seed=0)
    ref = step_response(
        region, Weights.default(), plant=spec, precondition_s=3.0, compiled=compiled
    )
    assert_allclose(log.y_true, ref.y, rtol=1e-9, atol=1e-9)
    assert_allclose(log.u, ref.u, rtol=1e-9, atol=1e-9)


def test_the_bench_brings_the_engine_to_the_start_point_before_the_step() -> None:
    """Held open-loop at the twin's start inputs, a plant whose parameters are off the twin's
    may start on the wrong side of the reference; the MPC holding the start reference first
    brings it to the start point, so the step is a step again."""
    from mpctune.refine.measured import measured_response
    from mpctune.refine.upload import parse_json
    from mpctune.sim.scenario import START_OFFSET

    region = default_regions()[7]
    request = run_request_controller(region, Weights.default())
    reference = np.asarray(region.reference)
    start = reference + START_OFFSET
    open_loop = BenchPlant(noise_std=QUIET, parameter_offset=0.1, precondition_s=0.0)
    held = BenchPlant(noise_std=QUIET, parameter_offset=0.1, precondition_s=3.0)
    y0_open = open_loop.simulate(request, run_seed=0).y_true[0]
    y0_held = held.simulate(request, run_seed=0).y_true[0]
    # the open-loop start lies beyond the reference: no step down at all
    assert abs(y0_open[0] - start[0]) > abs(START_OFFSET[0])
    # (held without integral action, a steady offset remains: the plant is not the twin)
    assert abs(y0_held[0] - start[0]) < 0.75 * abs(START_OFFSET[0])
    with pytest.raises(InvalidInputError, match="too far from the scenario's start"):
        measured_response(
            parse_json(open_loop.run(request, run_seed=0)),
            reference=reference,
            start_reference=start,
        )
    got = measured_response(
        parse_json(held.run(request, run_seed=0)), reference=reference, start_reference=start
    )
    assert np.isfinite(got.features).all()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sample_time_s": 0.003}, "whole number"),
        ({"parameter_offset": 0.7}, "parameter_offset"),
        ({"noise_std": (-1.0, 0.0)}, "noise_std"),
        ({"seed": -1}, "seed"),
        ({"precondition_s": -1.0}, "precondition_s"),
        ({"plant": "no-such-plant"}, "unknown plant"),
    ],
)
def test_bad_bench_settings_are_refused(
    request_body: dict[str, Any], kwargs: dict[str, Any], message: str
) -> None:
    with pytest.raises(InvalidInputError, match=message):
        BenchPlant(**kwargs).run(request_body, run_seed=0)
