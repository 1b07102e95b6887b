"""``mpctune plant regions`` and ``mpctune plant eudc``."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from mpctune.cli import app

runner = CliRunner()


def test_plant_regions_prints_twelve_regions_and_models():
    result = runner.invoke(app, ["plant", "regions"])
    assert result.exit_code == 0, result.output
    assert "106.4" in result.output and "241.4" in result.output  # spec's reference values
    assert "Discrete linear models" in result.output
    for k in range(12):
        assert f"│ {k:>2} │" in result.output


def test_plant_regions_reports_a_bad_reference_file(tmp_path):
    bad = tmp_path / "refs.json"
    bad.write_text(json.dumps({"n_e_rpm": [1, 2]}))
    result = runner.invoke(app, ["plant", "regions", "--references", str(bad)])
    assert result.exit_code == 1
    assert "malformed reference map" in result.output


def test_plant_eudc_summary():
    result = runner.invoke(app, ["plant", "eudc", "--dt", "0.1"])
    assert result.exit_code == 0, result.output
    assert "engine speed rpm" in result.output and "600.0" in result.output


def test_exported_reference_map_can_be_edited_and_passed_back(tmp_path):
    path = tmp_path / "refs.json"
    result = runner.invoke(app, ["plant", "references", str(path)])
    assert result.exit_code == 0, result.output
    data = json.loads(path.read_text())
    data["F_egr"] = [[v * 0.9 for v in row] for row in data["F_egr"]]
    path.write_text(json.dumps(data))
    result = runner.invoke(app, ["plant", "regions", "--references", str(path), "--no-models"])
    assert result.exit_code == 0, result.output
    assert "0.184" in result.output  # region 0: 0.9 × 0.204
    assert "Discrete linear models" not in result.output
