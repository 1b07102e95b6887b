"""``mpctune sim step`` / ``mpctune sim eudc`` and the weights-file formats."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mpctune.cli import app
from mpctune.cli.sim import load_weights_file
from mpctune.errors import InvalidInputError
from mpctune.mpc import Weights

runner = CliRunner()
SLOW_R = Weights(np.eye(4), np.eye(4), 3.0 * np.eye(3))


def test_weights_file_formats(tmp_path: Path) -> None:
    single = tmp_path / "one.json"
    single.write_text(json.dumps(SLOW_R.to_dict()))
    assert load_weights_file(single, 12)[7] == SLOW_R
    listed = tmp_path / "list.json"
    listed.write_text(json.dumps([Weights.default().to_dict()] * 11 + [SLOW_R.to_dict()]))
    got = load_weights_file(listed, 12)
    assert got[11] == SLOW_R and got[0] == Weights.default()
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"0": SLOW_R.to_dict()}))
    with pytest.raises(InvalidInputError, match="lacks regions"):
        load_weights_file(mapping, 2)
    assert load_weights_file(None, 3)[2] == Weights.default()


def test_step_command_writes_a_plot(tmp_path: Path) -> None:
    wfile = tmp_path / "w.json"
    wfile.write_text(json.dumps(SLOW_R.to_dict()))
    out = tmp_path / "step.html"
    res = runner.invoke(
        app, ["sim", "step", "--region", "5", "--weights", str(wfile), "--out", str(out)]
    )
    assert res.exit_code == 0, res.output
    html = out.read_text(encoding="utf-8")
    assert "Region 5" in html and "EGR rate F_egr (normalised)" in html


def test_step_command_refuses_bad_input(tmp_path: Path) -> None:
    res = runner.invoke(app, ["sim", "step", "--region", "12", "--out", str(tmp_path / "x")])
    assert res.exit_code != 0 and "region must be in 0..11" in res.output
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"P": np.eye(4).tolist(), "Q": np.eye(4).tolist(), "R": [[0.0]]}))
    res = runner.invoke(app, ["sim", "step", "--region", "0", "--weights", str(bad)])
    assert res.exit_code != 0 and "R must have shape" in res.output


@pytest.mark.slow
def test_eudc_command_writes_a_tracking_plot(tmp_path: Path) -> None:
    out = tmp_path / "eudc.html"
    res = runner.invoke(app, ["sim", "eudc", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "boost RMS" in res.output and "region switches" in out.read_text(encoding="utf-8")
