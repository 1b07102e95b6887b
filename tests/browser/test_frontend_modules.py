"""Unit checks of the browser app's pure ES modules (api.js, plots.js), run under Node.

No browser needed: the modules' pure functions are imported by Node 20+ (ES module syntax
detection) and their results compared here. Skipped when ``node`` is not installed.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mpctune.features import EXTENDED

JS = Path(__file__).resolve().parents[2] / "frontend" / "js"
NODE = shutil.which("node")

pytestmark = pytest.mark.skipif(NODE is None, reason="node is not installed")


def run_module(script: str) -> Any:
    """Run an ES-module script under Node and return what it printed as JSON."""
    done = subprocess.run(
        [str(NODE), "--input-type=module", "-e", script],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
        cwd=JS,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def item_json(t: np.ndarray, y: np.ndarray, features: dict[str, float]) -> str:
    names = list(EXTENDED.names)
    item = {
        "trajectory_id": 1,
        "region": 0,
        "source": "closed_loop",
        "probe": False,
        "series": {
            "t": t.tolist(),
            "y1": y.tolist(),
            "y2": y.tolist(),
            "y1_phys": (116.4e3 - 10e3 * y).tolist(),
            "y2_phys": (0.174 + 0.03 * y).tolist(),
            "r_phys": [106.4e3, 0.204],
            "y0_phys": [116.4e3, 0.174],
            "u": None,
        },
        "features": {
            "names": names,
            "values": [features.get(n, 0.0) for n in names],
            "units": list(EXTENDED.units),
        },
    }
    return json.dumps(item)


def test_output_features_match_the_extended_feature_names() -> None:
    values = {name: float(i + 1) for i, name in enumerate(EXTENDED.names)}
    script = f"""
      import {{ outputFeatures }} from "./plots.js";
      const item = {item_json(np.zeros(3), np.zeros(3), values)};
      const found = [1, 2].map((output) => outputFeatures(item.features, output));
      console.log(JSON.stringify(found));
    """
    boost, egr = run_module(script)
    for found, prefix in ((boost, "y1"), (egr, "y2")):
        assert found["overshoot"]["name"] == f"{prefix}_overshoot"
        assert found["undershoot"]["name"] == f"{prefix}_undershoot"
        assert found["settling"]["name"] == f"{prefix}_settling_time"
        assert found["overshoot"]["value"] == values[f"{prefix}_overshoot"]
        assert found["settling"]["unit"] == "s"


def test_physical_series_and_settling_band() -> None:
    t = np.linspace(0.0, 5.0, 11)
    y = 1.0 - np.exp(-t)
    script = f"""
      import {{ outputSeries }} from "./plots.js";
      const item = {item_json(t, y, {})};
      const s = item.series;
      const out = [outputSeries(s, 1, true), outputSeries(s, 2, true), outputSeries(s, 1, false)];
      console.log(JSON.stringify(out));
    """
    boost, egr, norm = run_module(script)
    np.testing.assert_allclose(boost["y"], (116.4e3 - 10e3 * y) * 1e-3, rtol=1e-12)
    assert boost["unit"] == "kPa"
    np.testing.assert_allclose([boost["lo"], boost["hi"]], [106.3, 106.5], rtol=1e-9)
    np.testing.assert_allclose([egr["lo"], egr["hi"]], [20.37, 20.43], rtol=1e-9)
    assert (norm["lo"], norm["hi"], norm["r"]) == (0.99, 1.01, 1)


def test_figure_marks_overshoot_undershoot_and_settling() -> None:
    t = np.linspace(0.0, 5.0, 251)
    y = 1.0 - np.exp(-2 * t) * np.cos(4 * t) - 0.3 * np.exp(-8 * t) * np.sin(8 * t)
    feats = {"y1_overshoot": 12.0, "y1_undershoot": 3.0, "y1_settling_time": 2.1}
    script = f"""
      import {{ responseFigure }} from "./plots.js";
      const fig = responseFigure({item_json(t, y, feats)}, 1);
      const traces = fig.data.map((d) => ({{ name: d.name, x: d.x, y: d.y, text: d.text }}));
      console.log(JSON.stringify(traces));
    """
    traces = {d["name"]: d for d in run_module(script)}
    assert traces["overshoot"]["x"] == [pytest.approx(t[np.argmax(y)])]
    assert traces["overshoot"]["text"] == ["overshoot 12 %"]
    assert traces["undershoot"]["y"] == [pytest.approx(y.min())]
    assert traces["settling time"]["x"] == [2.1, 2.1, 2.1]
    assert traces["reference"]["y"] == [0, 0, 1, 1]


def test_api_client_reports_status_code_and_field_errors() -> None:
    body = {
        "error": "validation_error",
        "detail": "invalid params",
        "fields": [{"field": "params.controller_set_id", "message": "Field required"}],
    }
    script = f"""
      import {{ ApiClient, ApiError }} from "./api.js";
      const calls = [];
      const fetchImpl = async (url, init) => {{
        calls.push({{ url, init }});
        return new Response(JSON.stringify({json.dumps(body)}), {{ status: 422 }});
      }};
      const api = new ApiClient({{ token: "tok", fetchImpl }});
      try {{ await api.submitJob("validate", {{}}); }} catch (err) {{
        console.log(JSON.stringify({{
          isApiError: err instanceof ApiError, status: err.status, code: err.code,
          detail: err.detail, url: calls[0].url, auth: calls[0].init.headers.Authorization,
          body: calls[0].init.body }}));
      }}
    """
    out = run_module(script)
    assert out["isApiError"] and out["status"] == 422 and out["code"] == "validation_error"
    assert out["detail"] == "invalid params\nparams.controller_set_id: Field required"
    assert out["url"] == "/api/v1/jobs"
    assert out["auth"] == "Bearer tok"
    assert json.loads(out["body"]) == {"kind": "validate", "params": {}}


def test_api_client_next_item_query_and_no_content() -> None:
    script = """
      import { ApiClient } from "./api.js";
      const urls = [];
      const fetchImpl = async (url) => {
        urls.push(url);
        return new Response(null, { status: 204 });
      };
      const api = new ApiClient({ fetchImpl });
      const item = await api.nextItem({ region: 3, exclude: [4, 9] });
      await api.nextItem();
      console.log(JSON.stringify({ item, urls }));
    """
    out = run_module(script)
    assert out["item"] is None
    assert out["urls"] == [
        "/api/v1/labelling/next?region=3&exclude=4%2C9",
        "/api/v1/labelling/next",
    ]


def test_api_client_does_not_repeat_field_errors_already_in_the_detail() -> None:
    message = "params.controller_set_id: Field required"
    body = {
        "error": "invalid_input",
        "detail": message,
        "fields": [{"field": "params.controller_set_id", "message": message}],
    }
    script = f"""
      import {{ ApiClient }} from "./api.js";
      const answer = JSON.stringify({json.dumps(body)});
      const fetchImpl = async () => new Response(answer, {{ status: 422 }});
      try {{ await new ApiClient({{ fetchImpl }}).submitJob("validate", {{}}); }}
      catch (err) {{ console.log(JSON.stringify(err.detail)); }}
    """
    assert run_module(script) == message


def test_describe_value_counts_long_lists_and_brackets_nested_objects() -> None:
    script = """
      globalThis.window = {};
      const { describeValue } = await import("./shell.js");
      const out = [
        describeValue({ n_labels: 20, raters: { 1: 4 }, ids: [1, 2, 3, 4, 5, 6, 7] }),
        describeValue([0.5, null]),
        describeValue({}),
      ];
      console.log(JSON.stringify(out));
    """
    assert run_module(script) == ["n_labels=20, raters={1: 4}, ids=7 values", "0.5, —", "—"]
