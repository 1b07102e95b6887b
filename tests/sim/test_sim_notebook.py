"""The notebook layer of step responses: ``StepResponse.features``, ``.plot()`` and the
first-compile notice."""

from __future__ import annotations

import logging
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose

from mpctune import compilation
from mpctune.features import EXTENDED, response_features
from mpctune.features.settling import settling_bands
from mpctune.mpc import Weights
from mpctune.plant import default_regions
from mpctune.sim import StepResponse, step_response


@pytest.fixture(scope="module")
def response() -> StepResponse:
    return step_response(default_regions()[5], Weights.default())


def test_features_are_the_response_features(response: StepResponse) -> None:
    expected = response_features(response, EXTENDED)
    assert response.features.feature_set is EXTENDED
    assert_allclose(response.features.values, expected.values, rtol=0, atol=0)
    assert response.features is response.features  # computed once


def test_plot_draws_outputs_band_reference_and_inputs(response: StepResponse) -> None:
    fig = response.plot()
    traces = {t.name: t for t in fig.data}
    # both normalised outputs, one per column of the first row
    outputs = [t for t in fig.data if t.name == "response 1"]
    assert len(outputs) == 2
    assert_allclose(outputs[0].y, response.y_norm[:, 0])
    assert_allclose(outputs[1].y, response.y_norm[:, 1])
    # the reference steps from 0 to 1 at t = 0
    assert list(traces["reference"].y) == [0.0, 0.0, 1.0, 1.0]
    # the ±1 % band is the one the settling-time feature measured (centred on the final value)
    bands = settling_bands(response.t, response.y_norm, EXTENDED.params)
    shaded = [t for t in fig.data if t.fill == "toself"]
    assert len(shaded) == 2
    for band, trace in zip(bands, shaded, strict=True):
        assert_allclose(
            [min(trace.y), max(trace.y)],
            [band.centre - 0.01, band.centre + 0.01],
            atol=1e-12,
        )
    # the three inputs in the second row
    inputs = [t for t in fig.data if t.yaxis == "y3"]
    assert len(inputs) == 3
    assert_allclose(np.column_stack([t.y for t in inputs]), response.u)
    assert [t.name for t in inputs] == [
        f"response 1: {n}" for n in ("throttle", "EGR valve", "VGT")
    ]


def test_plot_compares_responses_with_labels(response: StepResponse) -> None:
    other = step_response(default_regions()[5], Weights(np.eye(4), np.eye(4), 0.3 * np.eye(3)))
    fig = response.plot(other, labels=["before", "after"], title="region 5")
    names = {t.name for t in fig.data}
    assert {"before", "after", "before: VGT", "after: VGT"} <= names
    assert fig.layout.title.text == "region 5"
    with pytest.raises(ValueError, match="2 responses"):
        response.plot(other, labels=["only one"])


def test_compile_notice_announces_the_first_compilation_once(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import numba

    monkeypatch.setattr(compilation, "_announced", type(compilation._announced)())
    with compilation.compile_notice():
        numba.njit(lambda x: x + 1)(1)  # a fresh function: a real compilation
    with compilation.compile_notice():
        numba.njit(lambda x: x + 2)(1)
    err = capsys.readouterr().err
    assert err.count(compilation.MESSAGE) == 1
    assert compilation.compile_announced()


def test_compile_notice_goes_to_a_configured_logger(
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    caplog: pytest.LogCaptureFixture,
) -> None:
    import numba

    monkeypatch.setattr(compilation, "_announced", type(compilation._announced)())
    with caplog.at_level(logging.INFO, logger="mpctune.compile"), compilation.compile_notice():
        numba.njit(lambda x: x * 3)(1)
    assert [r.getMessage() for r in caplog.records] == [compilation.MESSAGE]
    assert compilation.MESSAGE not in capsys.readouterr().err


def test_compile_notice_is_silent_without_compilation(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(compilation, "_announced", type(compilation._announced)())
    with compilation.compile_notice():
        step_response(default_regions()[0], Weights.default())  # kernels compiled by now
    assert compilation.MESSAGE not in capsys.readouterr().err
    assert not compilation.compile_announced()


def test_importing_sim_imports_neither_features_nor_plotting() -> None:
    code = (
        "import sys, mpctune.sim; "
        "print(sorted(m for m in sys.modules if m.startswith(('mpctune.features', "
        "'mpctune.plotting', 'plotly'))))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


def test_building_the_default_regions_announces_a_first_compilation(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``default_regions()`` is most notebooks' first call: it compiles the plant kernels."""
    import numba

    from mpctune.plant import regions as regions_module

    built = default_regions()

    def compiling_build() -> object:
        numba.njit(lambda x: x - 1)(1)  # stands in for the plant kernels' first compilation
        return built

    monkeypatch.setattr(compilation, "_announced", type(compilation._announced)())
    monkeypatch.setattr(regions_module, "build_regions", compiling_build)
    regions_module.default_regions.cache_clear()
    try:
        assert regions_module.default_regions() is built
    finally:
        regions_module.default_regions.cache_clear()
    assert capsys.readouterr().err.count(compilation.MESSAGE) == 1
