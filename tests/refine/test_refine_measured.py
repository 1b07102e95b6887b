"""Bench uploads: parsers, resampling to the MPC grid, noise-robust features."""

from __future__ import annotations

import io
import json
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import scipy.io
from numpy.testing import assert_allclose, assert_array_equal
from scipy.optimize import lsq_linear

from mpctune.errors import InvalidInputError
from mpctune.features import EXTENDED, PAPER_8
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.refine.measured import measured_response, resample_to_grid, sample_noise, tv_denoise
from mpctune.refine.upload import MeasuredSeries, parse_csv, parse_json, parse_mat, parse_upload
from mpctune.sim import TS, StepResponse, step_response

REGION = default_regions()[5]
#: Realistic sensor noise per 100 Hz sample (p_im [Pa], EGR rate [-]).
NOISE = (500.0, 0.003)
NAMES = EXTENDED.names
SETTLING = [EXTENDED.index(f"{o}_settling_time") for o in ("y1", "y2")]
SSE = [EXTENDED.index(f"{o}_steady_state_error") for o in ("y1", "y2")]
OVERSHOOT = [EXTENDED.index(f"{o}_overshoot") for o in ("y1", "y2")]
UNDERSHOOT = [EXTENDED.index(f"{o}_undershoot") for o in ("y1", "y2")]
IAE = [EXTENDED.index(f"{o}_iae") for o in ("y1", "y2")]
EFFORT = [EXTENDED.index(f"{i}_effort") for i in ("u_thr", "u_egr", "u_vgt")]


@pytest.fixture(scope="module")
def twin() -> StepResponse:
    return step_response(REGION, Weights.default())


@pytest.fixture(scope="module")
def fast() -> StepResponse:  # settles in 0.55 s
    return step_response(REGION, Weights(np.eye(4), 100.0 * np.eye(4), np.eye(3)))


@pytest.fixture(scope="module")
def slow() -> StepResponse:  # settles in 2.3–2.5 s
    return step_response(REGION, Weights(np.eye(4), 0.1 * np.eye(4), np.eye(3)))


def bench_log(
    resp: StepResponse,
    *,
    t0: float = -0.5,
    dt: float = 0.01,
    rng: np.random.Generator | None = None,
    u: np.ndarray | None = None,
) -> MeasuredSeries:
    """The twin's response as a bench would log it: outputs interpolated to the bench rate
    (steady before the step), commands held over each 20 ms, optional sensor noise."""
    tb = (np.arange(round(t0 / dt), round(5.0 / dt) + 1) * dt).astype(np.float64)
    y = np.column_stack([np.interp(tb, resp.t, resp.y[:, j], left=resp.y0[j]) for j in (0, 1)])
    commands = resp.u if u is None else u
    uu = commands[np.clip(np.floor(tb / TS + 1e-9).astype(int), 0, commands.shape[0] - 1)]
    uu[tb < 0.0] = commands[0]
    if rng is not None:
        y = y + np.asarray(NOISE) * rng.standard_normal(y.shape)
    return MeasuredSeries(tb, y[:, 0], y[:, 1], uu)


def measure(resp: StepResponse, series: MeasuredSeries, **kwargs: Any) -> Any:
    return measured_response(series, reference=resp.reference, start_reference=resp.y0, **kwargs)


# --- parsers ----------------------------------------------------------------------------


def as_json(s: MeasuredSeries) -> dict[str, Any]:
    assert s.u is not None
    return {
        "sample_time_s": float(s.t[1] - s.t[0]),
        "t0_s": float(s.t[0]),
        "signals": {
            "p_im": (s.p_im / 1e3).tolist(),
            "egr_rate": (s.egr_rate * 100.0).tolist(),
            "u_egr": s.u[:, 1].tolist(),
            "u_vgt": s.u[:, 2].tolist(),
            "u_th": s.u[:, 0].tolist(),
        },
        "units": {"p_im": "kPa", "egr_rate": "%", "u_egr": "%", "u_vgt": "%", "u_th": "%"},
        "noise_std": {"p_im": 0.5, "egr_rate": 0.3},
        "bench": "cell-3",
    }


def as_csv(
    s: MeasuredSeries, header: str = "t [s],p_im [kPa],egr_rate [%],u_th,u_egr,u_vgt"
) -> str:
    assert s.u is not None
    cols = np.column_stack([s.t, s.p_im / 1e3, s.egr_rate * 100.0, s.u])
    return header + "\n" + "\n".join(",".join(repr(float(v)) for v in row) for row in cols) + "\n"


def as_mat(s: MeasuredSeries, **override: Any) -> bytes:
    assert s.u is not None
    data = {
        "t": s.t,
        "p_im": s.p_im / 1e5,
        "egr_rate": s.egr_rate,
        "u_th": s.u[:, 0],
        "u_egr": s.u[:, 1],
        "u_vgt": s.u[:, 2],
        "p_im_unit": "bar",
        "egr_rate_unit": "1",
    } | override
    buf = io.BytesIO()
    scipy.io.savemat(buf, data)
    return buf.getvalue()


PARSERS: dict[str, Callable[[MeasuredSeries], MeasuredSeries]] = {
    "json": lambda s: parse_json(as_json(s)),
    "csv": lambda s: parse_csv(as_csv(s)),
    "mat": lambda s: parse_mat(as_mat(s)),
    "upload-json": lambda s: parse_upload(
        "application/json; charset=utf-8", json.dumps(as_json(s)).encode()
    ),
    "upload-csv": lambda s: parse_upload("text/csv", as_csv(s).encode()),
    "upload-mat": lambda s: parse_upload("application/x-matlab-data", as_mat(s)),
}


@pytest.mark.parametrize("fmt", sorted(PARSERS))
def test_each_parser_round_trips_a_bench_log(twin: StepResponse, fmt: str) -> None:
    log = bench_log(twin)
    parsed = PARSERS[fmt](log)
    assert_allclose(parsed.t, log.t, rtol=0, atol=1e-12)
    assert_allclose(parsed.p_im, log.p_im, rtol=1e-12)  # kPa / bar → Pa
    assert_allclose(parsed.egr_rate, log.egr_rate, rtol=1e-12, atol=1e-15)  # % → fraction
    assert parsed.u is not None and log.u is not None
    assert_allclose(parsed.u, log.u, rtol=1e-12)  # columns (u_thr, u_egr, u_vgt)
    if fmt.endswith("json"):
        assert parsed.bench == "cell-3"
        assert parsed.noise_std == pytest.approx({"p_im": 500.0, "egr_rate": 0.003})


def test_a_log_without_inputs_parses_with_u_none() -> None:
    s = parse_csv("t [s],p_im [Pa],egr_rate [1]\n0,130000,0.09\n0.01,130100,0.091\n")
    assert s.u is None and s.bench is None and s.noise_std is None
    assert_allclose(s.p_im, [130000.0, 130100.0])


# --- resampling -------------------------------------------------------------------------


def test_block_averaging_is_the_mean_of_each_interval() -> None:
    # 5 ms bench from t = 0 with the sample index as value: grid sample k is the mean of the
    # indices in [k·20 ms − 10 ms, k·20 ms + 10 ms) (at k = 0 only [0, 10 ms)), the inputs
    # the mean over [k·20 ms, (k + 1)·20 ms), the interval the MPC holds them.
    i = np.arange(1001, dtype=np.float64)
    series = MeasuredSeries(i * 0.005, 1.3e5 + i, 0.1 + 1e-4 * i, np.column_stack([i, i, i]))
    t, y, u = resample_to_grid(series)
    assert t.shape == (251,) and y.shape == (251, 2) and u is not None and u.shape == (251, 3)
    assert_allclose(t, np.arange(251) * TS, atol=1e-12)
    k = np.arange(1, 250)
    assert_allclose(y[0, 0] - 1.3e5, 0.5)  # samples 0, 1
    assert_allclose(y[k, 0] - 1.3e5, 4 * k - 0.5)  # samples 4k − 2 … 4k + 1
    assert_allclose(y[250, 0] - 1.3e5, 999.0)  # samples 998, 999, 1000 (the log ends at 5 s)
    assert_allclose(u[k, 1], 4 * k + 1.5)  # samples 4k … 4k + 3
    assert_allclose(y[:, 1], 0.1 + 1e-4 * (y[:, 0] - 1.3e5), rtol=1e-12)


def test_a_bench_slower_than_the_grid_is_interpolated(twin: StepResponse) -> None:
    log = bench_log(twin, dt=0.05)
    t, y, _ = resample_to_grid(log)
    assert_allclose(y[:, 0], np.interp(t, log.t, log.p_im), rtol=1e-12)
    m = measure(twin, log)
    assert_allclose(m.features[SETTLING], twin.features.values[SETTLING], atol=0.1)
    assert_allclose(m.features[IAE], twin.features.values[IAE], atol=0.02)


def test_a_clean_bench_log_reproduces_the_twins_features(twin: StepResponse) -> None:
    m = measure(twin, bench_log(twin))
    base = twin.features.values
    assert (m.feature_set, m.feature_version) == (EXTENDED.name, EXTENDED.version)
    assert m.failure is None and m.y0_samples == 10  # the pre-step samples of the last 0.1 s
    assert_allclose(m.y0, twin.y0, rtol=1e-12)
    assert m.u is not None
    assert_allclose(m.u, twin.u, rtol=1e-12)  # held commands come back (to rounding)
    assert_allclose(m.features[EFFORT], base[EFFORT], rtol=1e-9)
    assert_allclose(m.features[SETTLING], base[SETTLING], atol=0.02)
    assert_allclose(m.features[IAE], base[IAE], atol=0.01)
    # block averaging of two 10 ms samples rounds the 0.1 s initial boost dip a little
    assert_allclose(
        m.features[UNDERSHOOT + OVERSHOOT + SSE], base[UNDERSHOOT + OVERSHOOT + SSE], atol=0.5
    )
    assert_allclose(m.y_phys, m.y0 + m.y_norm * (m.reference - m.y0), rtol=1e-12)
    # each grid sample averages the bench samples at t − 10 ms and t: about y(t − 5 ms)
    error = np.abs(m.y_measured - twin.y) / np.abs(twin.reference - twin.y0)
    assert np.all(error <= 0.04) and np.all(error[twin.t >= 1.0] <= 0.003)


def test_a_log_starting_at_the_step_takes_y0_from_its_first_sample(twin: StepResponse) -> None:
    m = measure(twin, bench_log(twin, t0=0.0))
    assert m.y0_samples == 1
    assert_allclose(m.y0, twin.y0, rtol=1e-12)
    assert_allclose(m.features[SETTLING], twin.features.values[SETTLING], atol=0.02)


# --- noise ------------------------------------------------------------------------------


def test_features_are_robust_to_sensor_noise(twin: StepResponse) -> None:
    rng = np.random.default_rng(0)
    base = twin.features.values
    noisy = np.array([measure(twin, bench_log(twin, rng=rng)) for _ in range(20)])
    diffs = np.array([m.features - base for m in noisy])
    print("\nfeature                  twin   mean Δ  max |Δ|   (20 runs, σ = 0.5 kPa, 0.003)")
    for j, name in enumerate(NAMES):
        print(
            f"{name:22s} {base[j]:7.3f} {diffs[:, j].mean():+8.3f} {np.abs(diffs[:, j]).max():8.3f}"
        )
    assert all(m.failure is None for m in noisy)  # no false not-settled or chatter
    # settling times [s]: typically within 0.5 s, never beyond 1.5 s
    assert np.all(np.abs(diffs[:, SETTLING]) <= 1.5)
    assert np.all(np.median(np.abs(diffs[:, SETTLING]), axis=0) <= 0.5)
    # steady-state error [%]: the tail mean of 0.5 s of noise and the denoising's shrinkage
    assert np.all(diffs[:, SSE] >= 0.0) and np.all(diffs[:, SSE] <= 3.5)
    assert np.all(np.abs(diffs[:, OVERSHOOT]) <= 1.0)  # no overshoot made of noise
    # undershoot [%]: no undershoot made of noise; the boost's 8 % dip of 0.1 s (0.8 kPa,
    # below the noise's 0.5 kPa per sample over 10 samples) is flattened (a known loss)
    assert np.all(diffs[:, UNDERSHOOT[1]] <= 1.0)
    assert np.all(diffs[:, UNDERSHOOT[0]] <= 1.0)
    assert np.all(np.abs(diffs[:, IAE]) <= 0.1)
    assert_allclose(diffs[:, EFFORT], 0.0, atol=1e-9)  # commands carry no sensor noise


def test_without_denoising_the_same_noise_unsettles_every_response(twin: StepResponse) -> None:
    rng = np.random.default_rng(0)
    raw = [measure(twin, bench_log(twin, rng=rng), denoise=False) for _ in range(5)]
    assert all(m.failure is not None and any(m.failure.not_settled) for m in raw)
    assert all(np.all(m.features[SETTLING] > 5.0) for m in raw)


def test_a_better_response_keeps_better_features_under_noise(
    fast: StepResponse, slow: StepResponse
) -> None:
    rng = np.random.default_rng(1)
    f = np.array([measure(fast, bench_log(fast, rng=rng)).features for _ in range(10)])
    s = np.array([measure(slow, bench_log(slow, rng=rng)).features for _ in range(10)])
    assert np.all(f[:, IAE] < s[:, IAE] - 0.3)  # 0.14 against 0.6–0.8 in the twin
    assert np.all(f[:, SETTLING[0]] < s[:, SETTLING[0]])
    assert np.all(np.median(f[:, SETTLING], axis=0) < np.median(s[:, SETTLING], axis=0) - 1.0)


def _alternating(resp: StepResponse, amplitude: float) -> np.ndarray:
    u = resp.u.copy()
    u[:, 1] += amplitude * np.where(np.arange(u.shape[0]) % 2 == 0, 1.0, -1.0)
    return u


def test_input_chatter_survives_noise_and_resampling(twin: StepResponse) -> None:
    # ±0.5 % on the EGR valve every MPC sample: a centred 20 ms average would cancel it.
    u = _alternating(twin, 0.5)
    rng = np.random.default_rng(2)
    for noise in (None, rng):
        m = measure(twin, bench_log(twin, u=u, rng=noise))
        assert m.u is not None
        assert_allclose(m.u, u, rtol=1e-12)
        assert m.failure is not None and m.failure.chattering == (True, True)


def test_a_chattering_controller_is_still_flagged_under_noise() -> None:
    resp = step_response(REGION, Weights(np.eye(4), np.eye(4), 0.1 * np.eye(3)), plant="wahlstrom")
    assert resp.features.failure is not None and all(resp.features.failure.chattering)
    rng = np.random.default_rng(3)
    for _ in range(3):
        m = measure(resp, bench_log(resp, rng=rng))
        assert m.failure is not None and m.failure.chattering == (True, True)


def test_the_noise_level_is_estimated_or_declared(twin: StepResponse) -> None:
    rng = np.random.default_rng(4)
    assert sample_noise(rng.normal(0.0, 2.0, 2000)) == pytest.approx(2.0, rel=0.1)
    log = bench_log(twin, rng=rng)
    m = measure(twin, log)
    assert_allclose(m.noise_std, NOISE, rtol=0.15)
    declared = MeasuredSeries(log.t, log.p_im, log.egr_rate, log.u, noise_std={"p_im": 2000.0})
    assert measure(twin, declared).noise_std[0] == 2000.0  # a larger declared noise wins


def test_tv_denoise_is_the_exact_minimiser() -> None:
    rng = np.random.default_rng(5)
    for _ in range(50):
        n = int(rng.integers(2, 30))
        y = np.cumsum(rng.standard_normal(n)) + rng.standard_normal(n)
        lam = float(rng.uniform(0.01, 3.0))
        # dual: x = y − Dᵀz with |z| ≤ λ, a box-constrained least-squares problem
        d = np.zeros((n, n - 1))
        d[np.arange(n - 1), np.arange(n - 1)], d[np.arange(1, n), np.arange(n - 1)] = -1.0, 1.0
        z = lsq_linear(d, y, bounds=(-lam, lam), method="bvls", tol=1e-14).x
        assert_allclose(tv_denoise(y, lam), y - d @ z, atol=1e-9)
    assert_array_equal(tv_denoise(np.array([1.0, 2.0]), 0.0), [1.0, 2.0])


# --- malformed uploads ------------------------------------------------------------------


def _body(**change: Any) -> dict[str, Any]:
    body: dict[str, Any] = {
        "sample_time_s": 0.01,
        "t0_s": 0.0,
        "signals": {"p_im": [130.0, 130.1, 130.2], "egr_rate": [9.0, 9.1, 9.2]},
        "units": {"p_im": "kPa", "egr_rate": "%"},
    }
    for key, value in change.items():
        section, _, field = key.partition("__")
        if field:
            body[section] = {**body[section], field: value}
        else:
            body[section] = value
    return body


_CSV = "t [s],p_im [kPa],egr_rate [%]\n"
MALFORMED: dict[str, tuple[Callable[[], object], str]] = {
    "unknown unit": (lambda: parse_json(_body(units__p_im="psi")), r"p_im: unknown unit 'psi'"),
    "kPa declared as Pa": (
        lambda: parse_json(_body(units__p_im="Pa")),
        r"p_im: values 130 … 130.2 Pa are implausible .* look like kPa",
    ),
    "% declared as fraction": (
        lambda: parse_json(_body(units__egr_rate="1")),
        r"egr_rate: values 9 … 9.2 1 are implausible .* look like %",
    ),
    "EGR rate out of range": (
        lambda: parse_json(_body(signals__egr_rate=[-50.0, 9.1, 9.2])),
        r"egr_rate: values -50 … 9.2 % are implausible",
    ),
    "NaN": (
        lambda: parse_json(_body(signals__p_im=[130.0, float("nan"), 130.2])),
        r"p_im: non-finite value at sample 1",
    ),
    "null": (
        lambda: parse_upload(
            "application/json",
            b'{"sample_time_s": 0.01, "signals": {"p_im": [130, 130, null],'
            b' "egr_rate": [9, 9, 9]}, "units": {"p_im": "kPa", "egr_rate": "%"}}',
        ),
        r"p_im: non-finite value at sample 2",
    ),
    "different lengths": (
        lambda: parse_json(_body(signals__egr_rate=[9.0, 9.1])),
        r"signals of different lengths",
    ),
    "one sample": (
        lambda: parse_json(_body(signals={"p_im": [130.0], "egr_rate": [9.0]})),
        r"fewer than 2 samples",
    ),
    "time going back": (
        lambda: parse_csv(_CSV + "0,130,9\n0.02,130,9\n0.01,130,9\n"),
        r"t: time not strictly increasing at sample 2",
    ),
    "uneven time": (
        lambda: parse_csv(_CSV + "0,130,9\n0.01,130,9\n0.0205,130,9\n0.03,130,9\n"),
        r"t: uneven sample time",
    ),
    "slow bench": (
        lambda: parse_json(_body(sample_time_s=0.2)),
        r"sample_time_s: sample time 0.2 s exceeds the maximum 0.1 s",
    ),
    "CSV unit missing": (
        lambda: parse_csv("t [s],p_im,egr_rate [%]\n0,130,9\n0.01,130,9\n"),
        r"p_im: unit missing",
    ),
    "CSV not a number": (
        lambda: parse_csv(_CSV + "0,130,9\n0.01,abc,9\n"),
        r"p_im: row 3: 'abc' is not a number",
    ),
    "signal missing": (
        lambda: parse_json(_body(signals={"p_im": [130.0, 130.0]})),
        r"egr_rate: signal missing",
    ),
    "some inputs": (
        lambda: parse_json(_body(signals__u_egr=[1.0, 1.0, 1.0], signals__u_th=[1.0, 1.0, 1.0])),
        r"inputs \['u_vgt'\] missing",
    ),
    "unknown signal": (
        lambda: parse_json(_body(signals__speed=[1.0, 1.0, 1.0])),
        r"unknown signals \['speed'\]",
    ),
    "malformed JSON": (lambda: parse_upload("application/json", b"{"), r"malformed JSON"),
    "content type": (
        lambda: parse_upload("application/xml", b"<log/>"),
        r"unsupported content type 'application/xml'",
    ),
    "not a .mat file": (
        lambda: parse_upload("application/x-matlab-data", b"not a mat file at all"),
        r"not a readable MATLAB v5 .mat file",
    ),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_a_malformed_upload_is_refused_naming_the_problem(case: str) -> None:
    call, message = MALFORMED[case]
    with pytest.raises(InvalidInputError, match=message):
        call()


def test_a_mat_file_without_units_is_refused(twin: StepResponse) -> None:
    data = io.BytesIO()
    log = bench_log(twin)
    scipy.io.savemat(data, {"t": log.t, "p_im": log.p_im, "egr_rate": log.egr_rate})
    with pytest.raises(InvalidInputError, match=r"p_im_unit: missing"):
        parse_mat(data.getvalue())


@pytest.mark.parametrize(("t0", "end"), [(0.5, 5.0), (-0.5, 3.0)])
def test_a_log_not_covering_the_step_is_refused(twin: StepResponse, t0: float, end: float) -> None:
    log = bench_log(twin, t0=t0)
    keep = log.t <= end + 1e-9
    assert log.u is not None
    short = MeasuredSeries(log.t[keep], log.p_im[keep], log.egr_rate[keep], log.u[keep])
    with pytest.raises(InvalidInputError, match=r"t: the log covers .* the step needs 0 … 5 s"):
        measure(twin, short)


def test_half_a_bench_sample_of_slack_is_allowed(twin: StepResponse) -> None:
    log = bench_log(twin, t0=0.0)
    assert log.u is not None
    # 0.005 … 4.995 s at 10 ms: each end half a sample inside the step
    late = MeasuredSeries(log.t[:-1] + 0.005, log.p_im[:-1], log.egr_rate[:-1], log.u[:-1])
    m = measure(twin, late)
    assert_allclose(m.features[SETTLING], twin.features.values[SETTLING], atol=0.05)


def test_a_log_far_from_the_start_reference_is_refused(twin: StepResponse) -> None:
    with pytest.raises(InvalidInputError, match=r"egr_rate: the log starts at .* too far"):
        measured_response(
            bench_log(twin),
            reference=twin.reference,
            start_reference=twin.y0 + np.array([0.0, -0.2]),
        )


def test_features_needing_inputs_are_refused_without_them(twin: StepResponse) -> None:
    log = bench_log(twin)
    bare = MeasuredSeries(log.t, log.p_im, log.egr_rate)
    with pytest.raises(InvalidInputError, match=r"no inputs .* feature set extended needs"):
        measure(twin, bare)
    assert measure(twin, bare, feature_set=PAPER_8).features.shape == (8,)
