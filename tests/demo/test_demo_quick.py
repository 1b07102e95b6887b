"""`mpctune demo --quick`: the whole framework through a real local service, small budgets,
with a feedback campaign of two rounds answered through the labelling API."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_demo_quick_beats_default_in_every_region(tmp_path: Path) -> None:
    report = tmp_path / "report.html"
    argv = [sys.executable, "-m", "mpctune.cli", "demo", "--quick", "--require-all-improved"]
    proc = subprocess.run(
        [*argv, "--report", str(report), "--workspace", str(tmp_path / "ws")],
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    last = proc.stdout.strip().splitlines()[-1]
    m = re.fullmatch(
        r"demo wall_s=([\d.]+) labels=(\d+) regions_improved=(\d+)/12 mean_score_gain=(-?[\d.]+)"
        r" campaign_rounds=(\d+) answers=(\d+)",
        last,
    )
    assert m, last
    # The quick demo's 36 cold-start grades and the campaign's grade items all went through
    # the labelling API (how the answers split into grades and comparisons is the rounds').
    assert int(m.group(2)) > 36
    assert int(m.group(3)) == 12
    assert float(m.group(4)) > 0.0
    assert int(m.group(5)) >= 1  # a campaign, not one round: its rounds were answered
    assert 0 < int(m.group(6)) <= 36  # answers within the quick campaign's budget
    html = report.read_text()
    assert "Label efficiency" in html and "EUDC tracking" in html
    assert "Campaign rounds" in html and "Feedback campaign, round by round" in html
    # The service really stored what the demo did: labels, a cost model, a validated set.
    import sqlite3

    db = sqlite3.connect(tmp_path / "ws" / "mpctune.db")
    try:
        assert db.execute("select count(*) from labels").fetchone()[0] == int(m.group(2))
        statuses = dict(db.execute("select kind, min(status) from jobs group by kind").fetchall())
    finally:
        db.close()
    assert statuses == {
        "generate": "succeeded",
        "campaign": "succeeded",
        "train": "succeeded",
        "tune": "succeeded",
        "validate": "succeeded",
    }
