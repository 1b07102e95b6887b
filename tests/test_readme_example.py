"""The README's notebook example runs as written (with a small tuning budget)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
SECTION = "## From a notebook"
MAX_LINES = 25


def notebook_example() -> str:
    """The first Python code block of the README's "From a notebook" section."""
    text = README.read_text(encoding="utf-8")
    start = text.index(SECTION)
    end = text.find("\n## ", start + len(SECTION))
    section = text[start : end if end != -1 else len(text)]
    match = re.search(r"```python\n(.*?)```", section, flags=re.DOTALL)
    assert match is not None, "no python block in the README's notebook section"
    return match.group(1)


def test_example_is_short() -> None:
    code = notebook_example()
    assert 0 < len(code.strip().splitlines()) <= MAX_LINES


def test_example_runs_and_shows_the_before_after_figure(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import plotly.graph_objects as go

    from mpctune.tuning import presets

    # The example tunes with the default preset; run it on a small one (23 evaluations).
    small = presets.DEFAULT.with_overrides(n_initial=4, n_restarts=1, iterations=2)
    monkeypatch.setitem(presets.PRESETS, "default", small)
    shown: list[Any] = []
    monkeypatch.setattr(go.Figure, "show", lambda fig, *a, **k: shown.append(fig))

    namespace: dict[str, Any] = {"__name__": "readme_example"}
    exec(compile(notebook_example(), str(README), "exec"), namespace)

    result = namespace["result"]
    assert result.preset == small and result.evaluations == small.evaluations
    assert result.cost <= result.default_cost  # the default weights are among the starts
    assert "y1_settling_time*1 + " in result.provenance.name  # the cost written by name
    out = capsys.readouterr().out
    assert f"-> {result.cost:.2f} (tuned)" in out
    assert "'y1_settling_time'" in out  # the tuned response's features, by name
    (fig,) = shown
    legend = {t.name for t in fig.data if t.showlegend is not False}
    assert {"reference", "default weights", "tuned"} <= legend
