"""``mpctune tune`` writes weights that ``mpctune sim`` can read."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from mpctune.cli import app
from mpctune.cli.sim import load_weights_file
from mpctune.mpc import Weights


def test_tune_command_writes_region_weights(tmp_path: Path) -> None:
    out = tmp_path / "w.json"
    args = ["tune", "--calibrator", "balanced", "--regions", "2", "--initial-points", "3",
            "--iterations", "1", "--workers", "1", "--out", str(out)]  # fmt: skip
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert set(data) == {"2", "_summary"}
    (summary,) = data["_summary"]
    assert summary["region"] == 2 and summary["evaluations"] == 1 + 3 + 2 * 9
    assert summary["score_tuned"] <= summary["score_initial_best"]
    assert isinstance(Weights.from_dict(data["2"]), Weights)
    data.pop("_summary")
    full = {str(i): data["2"] for i in range(12)}
    out.write_text(json.dumps(full))
    assert load_weights_file(out, 12)[2] == Weights.from_dict(data["2"])


def test_tune_command_needs_exactly_one_objective(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["tune", "--out", str(tmp_path / "x.json")])
    assert result.exit_code != 0
    assert "exactly one" in result.output
