"""The demo's HTML report: the campaign's rounds, label efficiency, before/after step
responses, EUDC tracking."""

from __future__ import annotations

from pathlib import Path

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from mpctune.demo.run import DemoResult, RoundFigure


def _label_curve(result: DemoResult) -> go.Figure:
    n = [c[0] for c in result.label_curve]
    rho = [c[1] for c in result.label_curve]
    fig = go.Figure(go.Scatter(x=n, y=rho, mode="lines+markers", name="held-out Spearman ρ"))
    fig.update_layout(
        title="Label efficiency: cost model's held-out rank correlation vs grades given",
        xaxis_title="grades given",
        yaxis_title="Spearman ρ (test split)",
        yaxis_range=[0, 1],
    )
    return fig


def _round_name(r: RoundFigure) -> str:
    return "delivered" if r.round == 0 else f"round {r.round}"


def _rounds(result: DemoResult) -> go.Figure | None:
    """Per round: regions improved and mean gain under the true cost."""
    if not result.rounds:
        return None
    names = [_round_name(r) for r in result.rounds]
    fig = make_subplots(specs=[[{"secondary_y": True}]])
    fig.add_trace(
        go.Bar(x=names, y=[r.regions_improved for r in result.rounds], name="regions improved"),
        secondary_y=False,
    )
    fig.add_trace(
        go.Scatter(
            x=names, y=[r.mean_gain for r in result.rounds], mode="lines+markers", name="mean gain"
        ),
        secondary_y=True,
    )
    fig.update_layout(
        title="Campaign rounds: each round's tuned set against the default (true cost)"
    )
    fig.update_yaxes(title_text="regions improved", range=[0, 12.5], secondary_y=False)
    fig.update_yaxes(title_text="mean gain (badness points)", secondary_y=True)
    return fig


def _rounds_table(result: DemoResult) -> str:
    rows = "".join(
        f"<tr><td>{_round_name(r)}</td><td>{r.answers}</td><td>{r.labels}</td>"
        f"<td>{r.rho:.3f}</td><td>{r.regions_improved}/{r.n_regions}</td>"
        f"<td>{r.mean_gain:+.3f}</td>"
        f"<td>{'' if r.mean_confidence is None else f'{r.mean_confidence:.2f}'}</td></tr>"
        for r in result.rounds
    )
    return (
        "<table border=1 cellpadding=4><tr><th>set</th><th>campaign answers so far</th>"
        "<th>labels its model saw</th><th>model's held-out ρ (test, or dev without one)</th>"
        "<th>regions improved</th>"
        "<th>mean gain</th><th>mean confidence</th></tr>"
        f"{rows}</table>"
        f"<p>Stopped: {result.stop_reason}; {result.comparisons} comparisons given.</p>"
    )


def _responses(result: DemoResult) -> go.Figure:
    regions = sorted(result.responses)
    fig = make_subplots(
        rows=len(regions),
        cols=2,
        shared_xaxes=True,
        subplot_titles=[f"region {r} {lbl}" for r in regions for lbl in ("boost", "EGR rate")],
        vertical_spacing=0.02,
    )
    for row, region in enumerate(regions, start=1):
        data = result.responses[region]
        for col, key in enumerate(("y1", "y2"), start=1):
            for which, dash in (("default", "dot"), ("tuned", "solid")):
                fig.add_trace(
                    go.Scatter(
                        x=data["t"],
                        y=data[which][key],
                        name=which,
                        line={"dash": dash},
                        legendgroup=which,
                        showlegend=row == 1 and col == 1,
                    ),
                    row=row,
                    col=col,
                )
    fig.update_layout(
        title="Step responses (normalised) before (dotted) and after (solid) tuning",
        height=260 * len(regions),
    )
    return fig


def _cycle(result: DemoResult) -> go.Figure | None:
    if not result.cycle:
        return None
    c = result.cycle
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, subplot_titles=["boost", "EGR rate"])
    for row, (y, ref) in enumerate((("boost", "boost_ref"), ("egr", "egr_ref")), start=1):
        fig.add_trace(
            go.Scatter(x=c["t"], y=c[ref], name="reference", line={"dash": "dash"}), row, 1
        )
        fig.add_trace(go.Scatter(x=c["t"], y=c[y], name="tuned switched MPC"), row, 1)
    fig.update_layout(title="EUDC tracking with the tuned controllers", height=700)
    return fig


def _table(result: DemoResult) -> str:
    rows = "".join(
        f"<tr><td>{s.region}</td><td>{s.theta[0]:.0f} rpm / {s.theta[1]:.0f} mg</td>"
        f"<td>{s.default:.3f}</td><td>{s.tuned:.3f}</td><td>{s.gain:+.3f}</td></tr>"
        for s in result.scores
    )
    return (
        "<table border=1 cellpadding=4><tr><th>region</th><th>operating point</th>"
        "<th>default badness</th><th>tuned badness</th><th>gain</th></tr>"
        f"{rows}</table>"
    )


def write_report(result: DemoResult, path: Path) -> Path:
    """Write one self-contained HTML file (plotly.js inlined, works offline)."""
    figures = [
        f for f in (_rounds(result), _label_curve(result), _responses(result), _cycle(result)) if f
    ]
    parts = [
        fig.to_html(full_html=False, include_plotlyjs="inline" if i == 0 else False)
        for i, fig in enumerate(figures)
    ]
    html = (
        "<!doctype html><html><head><meta charset='utf-8'><title>mpctune demo</title></head>"
        "<body style='font-family:sans-serif;max-width:1200px;margin:auto'>"
        f"<h1>mpctune demo</h1><p><code>{result.headline()}</code></p>"
        "<h2>Feedback campaign, round by round</h2>"
        f"{_rounds_table(result)}"
        "<h2>Scores under the simulated calibrator's true cost (lower is better)</h2>"
        f"{_table(result)}<h2>Tracking over the EUDC</h2><pre>{result.tracking}</pre>"
        + "".join(parts)
        + "</body></html>"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(html, encoding="utf-8")
    return path
