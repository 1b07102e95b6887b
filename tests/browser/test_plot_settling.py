"""The grade plot draws the feature code's settling band (Node checks of plots.js).

The band, final-value line and steady-state error marker of ``responseFigure`` must be the
numbers :func:`mpctune.features.settling.settling_bands` returns for the same response.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_frontend_modules import NODE, item_json, run_module

from mpctune.features import EXTENDED, step_features
from mpctune.features.settling import settling_bands

pytestmark = pytest.mark.skipif(NODE is None, reason="node is not installed")


def _levelling_item(final: float) -> tuple[dict[str, object], np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 5.0, 251)
    y = final * (1.0 - np.exp(-t / 0.4))
    yy = np.column_stack([y, y])
    feats = step_features(t, yy, u=np.full((t.size, 3), 50.0)).as_dict()
    item = json.loads(item_json(t, y, feats))
    item["settling"] = [
        {
            "output": b.output,
            "centre": b.centre,
            "half_width": b.half_width,
            "tail_start": b.tail_start,
            "steady_state_error": b.steady_state_error,
        }
        for b in settling_bands(t, yy, EXTENDED.params)
    ]
    return item, t, yy


def _figure(item: dict[str, object], physical: bool) -> dict[str, object]:
    script = f"""
      import {{ responseFigure }} from "./plots.js";
      const fig = responseFigure({json.dumps(item)}, 1, {{ physical: {json.dumps(physical)} }});
      console.log(JSON.stringify({{ data: fig.data.map((d) => ({{ name: d.name, x: d.x, y: d.y,
        text: d.text }})), shapes: fig.layout.shapes, range: fig.layout.yaxis.range }}));
    """
    out: dict[str, object] = run_module(script)
    return out


def test_band_final_value_and_error_come_from_the_feature_code() -> None:
    item, t, yy = _levelling_item(0.89)
    band = item["settling"][0]  # type: ignore[index]
    fig = _figure(item, physical=False)
    traces = {d["name"]: d for d in fig["data"]}  # type: ignore[attr-defined]
    rect, lo, hi = fig["shapes"]  # type: ignore[misc]
    # Dotted edges at exactly centre ± half-width (not around the reference 1).
    assert lo["y0"] == pytest.approx(band["centre"] - 0.01, abs=1e-12)
    assert hi["y0"] == pytest.approx(band["centre"] + 0.01, abs=1e-12)
    assert abs(band["centre"] - 0.89) < 1e-3
    # Shading widened to at least ±3 % of the y range, centred on the final value.
    span = fig["range"][1] - fig["range"][0]  # type: ignore[index]
    assert rect["y1"] - rect["y0"] >= 2 * 0.03 * span - 1e-12
    assert (rect["y0"] + rect["y1"]) / 2 == pytest.approx(band["centre"], abs=1e-12)
    final = traces["final value"]
    assert final["y"] == [pytest.approx(band["centre"])] * 2
    assert final["x"][0] == pytest.approx(band["tail_start"])
    assert final["text"][1] == "final value 0.89"
    sse = traces["steady-state error"]
    assert sse["y"] == [1, pytest.approx(band["centre"])]
    assert sse["text"][1] == "steady-state error 11 %"
    # The settling marker is where the response enters this band.
    ts = step_features(t, yy, u=np.full((t.size, 3), 50.0))["y1_settling_time"]
    assert traces["settling time"]["x"][0] == pytest.approx(ts)
    inside = np.abs(yy[:, 0] - band["centre"]) <= 0.01
    assert np.all(inside[t > ts + 0.02]) and not inside[t < ts - 0.02].any()


def test_physical_band_is_the_same_band_in_kpa() -> None:
    item, _, _ = _levelling_item(0.89)
    band = item["settling"][0]  # type: ignore[index]
    _, lo, hi = _figure(item, physical=True)["shapes"]  # type: ignore[misc]
    y0, r = 116.4, 106.4  # kPa (item_json)
    centre = y0 + band["centre"] * (r - y0)
    assert (lo["y0"], hi["y0"]) == (pytest.approx(centre - 0.1), pytest.approx(centre + 0.1))


def test_no_error_marker_when_the_response_reaches_the_reference() -> None:
    item, _, _ = _levelling_item(1.0)
    names = [d["name"] for d in _figure(item, physical=False)["data"]]  # type: ignore[attr-defined]
    assert "final value" in names and "steady-state error" not in names
