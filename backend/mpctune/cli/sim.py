"""``mpctune sim step`` and ``mpctune sim eudc``: closed-loop plots to HTML files.

Weights files are JSON: either one ``{"P": [[...]], "Q": [[...]], "R": [[...]]}`` for
every region, a list of 12 such objects (by region index), or an object mapping region
indices (``"0"`` … ``"11"``) to them.  Without a file the default tuning P = Q = I, R = I
is used.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from mpctune.conventions import SETTLING_BAND

if TYPE_CHECKING:
    from mpctune.mpc import Weights
    from mpctune.sim import CycleRun, StepResponse

sim_app = typer.Typer(help="Closed-loop simulations of the switched MPC.", no_args_is_help=True)

_BAND = SETTLING_BAND  # the features' band, drawn in the figures


def load_weights_file(path: Path | None, n_regions: int) -> dict[int, Weights]:
    """Per-region weights from a JSON file (formats in the module docstring)."""
    from mpctune.errors import InvalidInputError
    from mpctune.mpc import Weights

    if path is None:
        return {i: Weights.default() for i in range(n_regions)}
    try:
        data: Any = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"cannot read weights file {path}: {exc}") from exc
    if isinstance(data, dict) and {"P", "Q", "R"} <= set(data):
        w = Weights.from_dict(data)
        return {i: w for i in range(n_regions)}
    if isinstance(data, list):
        items = dict(enumerate(data))
    elif isinstance(data, dict):
        items = {int(k): v for k, v in data.items()}
    else:
        raise InvalidInputError("weights file must hold an object or a list")
    missing = sorted(set(range(n_regions)) - set(items))
    if missing:
        raise InvalidInputError(f"weights file lacks regions {missing}")
    return {i: Weights.from_dict(items[i]) for i in range(n_regions)}


def step_figure(resp: StepResponse) -> Any:
    """Plotly figure: normalised boost and EGR rate with reference and 1 % band, inputs."""
    from plotly.subplots import make_subplots

    names = ("boost p_im (normalised)", "EGR rate F_egr (normalised)", "inputs [% open]")
    fig = make_subplots(rows=3, cols=1, shared_xaxes=True, subplot_titles=names)
    for j in range(2):
        row = j + 1
        fig.add_hrect(y0=1 - _BAND, y1=1 + _BAND, line_width=0, fillcolor="green",
                      opacity=0.15, row=row, col=1)  # fmt: skip
        fig.add_scatter(x=resp.t, y=resp.y_norm[:, j], name=names[j].split(" (")[0],
                        row=row, col=1)  # fmt: skip
        fig.add_scatter(x=[resp.t[0], resp.t[-1]], y=[1.0, 1.0], mode="lines",
                        line={"dash": "dash", "color": "black"}, name="reference",
                        showlegend=j == 0, row=row, col=1)  # fmt: skip
    for j, name in enumerate(("throttle", "EGR", "VGT")):
        fig.add_scatter(x=resp.t, y=resp.u[:, j], name=name, line_shape="hv", row=3, col=1)
    fig.update_xaxes(title_text="t [s]", row=3, col=1)
    ref = resp.reference
    fig.update_layout(
        title=(
            f"Region {resp.region_index} (n_e {resp.theta[0]:g} rpm, u_δ {resp.theta[1]:g} mg),"
            f" {resp.plant}: r = {ref[0] / 1e3:.1f} kPa, F_egr {ref[1]:.3f}"
        ),
        height=850,
    )
    return fig


def cycle_figure(run: CycleRun) -> Any:
    """Plotly figure: boost and EGR rate against their references, active region, inputs."""
    from plotly.subplots import make_subplots

    tr = run.tracking
    titles = (
        f"boost [kPa] (RMS error {tr.boost_rms_kpa:.2f}, max {tr.boost_max_kpa:.2f})",
        f"EGR rate [-] (RMS error {tr.egr_rms:.4f}, max {tr.egr_max:.4f})",
        "active region",
        "inputs [% open]",
    )
    fig = make_subplots(rows=4, cols=1, shared_xaxes=True, subplot_titles=titles)
    scale = (1e-3, 1.0)
    for j in range(2):
        fig.add_scatter(x=run.t, y=run.y[:, j] * scale[j], name=("p_im", "F_egr")[j],
                        row=j + 1, col=1)  # fmt: skip
        fig.add_scatter(x=run.t, y=run.reference[:, j] * scale[j], name="reference",
                        line={"dash": "dash", "color": "black"}, showlegend=j == 0,
                        row=j + 1, col=1)  # fmt: skip
    fig.add_scatter(x=run.t, y=run.region_index, name="region", line_shape="hv", row=3, col=1)
    for j, name in enumerate(("throttle", "EGR", "VGT")):
        fig.add_scatter(x=run.t, y=run.u[:, j], name=name, line_shape="hv", row=4, col=1)
    fig.update_xaxes(title_text="t [s]", row=4, col=1)
    fig.update_layout(
        title=f"EUDC, switched MPC on {run.plant}: {run.n_switches} region switches",
        height=1100,
    )
    return fig


PlantOpt = Annotated[str, typer.Option(help="Plant: airpath4 or wahlstrom.")]
WeightsOpt = Annotated[
    Path | None, typer.Option("--weights", help="JSON weights file (see mpctune sim --help).")
]


@sim_app.command("step")
def step_command(
    region: Annotated[int, typer.Option("--region", help="Region index 0-11.")],
    weights: WeightsOpt = None,
    plant: PlantOpt = "airpath4",
    out: Annotated[Path, typer.Option(help="Output HTML file.")] = Path("step_response.html"),
) -> None:
    """Plot one region's 5 s closed-loop step response to an HTML file."""
    from mpctune.errors import MpctuneError
    from mpctune.plant import default_regions
    from mpctune.sim import step_response

    try:
        regions = default_regions()
        if not 0 <= region < len(regions):
            raise typer.BadParameter(f"region must be in 0..{len(regions) - 1}")
        w = load_weights_file(weights, len(regions))[region]
        resp = step_response(regions[region], w, plant=plant)
    except MpctuneError as exc:
        raise typer.BadParameter(str(exc)) from exc
    step_figure(resp).write_html(out, include_plotlyjs=True)
    typer.echo(f"wrote {out} (QP: {resp.stats.to_dict()})")


@sim_app.command("eudc")
def eudc_command(
    weights: WeightsOpt = None,
    plant: PlantOpt = "airpath4",
    out: Annotated[Path, typer.Option(help="Output HTML file.")] = Path("eudc_tracking.html"),
) -> None:
    """Run the switched MPC over the EUDC and plot its tracking to an HTML file."""
    from mpctune.errors import MpctuneError
    from mpctune.plant import default_regions
    from mpctune.sim import cycle_run

    try:
        n = len(default_regions())
        run = cycle_run(load_weights_file(weights, n), plant=plant)
    except MpctuneError as exc:
        raise typer.BadParameter(str(exc)) from exc
    cycle_figure(run).write_html(out, include_plotlyjs=True)
    tr = run.tracking
    typer.echo(
        f"wrote {out}: boost RMS {tr.boost_rms_kpa:.2f} kPa (max {tr.boost_max_kpa:.2f}), "
        f"EGR RMS {tr.egr_rms:.4f} (max {tr.egr_max:.4f}), {run.n_switches} switches"
    )


def register(app: typer.Typer) -> None:
    """Add the ``sim`` command group to the ``mpctune`` app."""
    app.add_typer(sim_app, name="sim")
