"""``mpctune plant regions`` (the 12 regions' steady states and linear models),
``mpctune plant references`` (export the reference map to edit) and ``mpctune plant eudc``
(a summary of the drive-cycle profile)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

if TYPE_CHECKING:
    import numpy as np
    import numpy.typing as npt
    from rich.console import Console

    from mpctune.plant import Region

plant_app = typer.Typer(help="The air-path plant: regions, drive cycle.", no_args_is_help=True)


def _matrix(m: npt.NDArray[np.float64]) -> str:
    return "\n".join("  ".join(f"{v: .4g}" for v in row) for row in m)


def _region_table(regions: tuple[Region, ...], console: Console) -> None:
    from rich.table import Table

    table = Table(title="Operating regions (feedforward at the reference)", show_lines=True)
    for col in ("#", "n_e rpm", "u_δ mg", "p_im,ref kPa", "F_egr,ref", "x_r*", "u_r* %"):
        table.add_column(col, justify="right")
    for r in regions:
        x = r.x_ss
        table.add_row(
            str(r.index),
            f"{r.theta[0]:.0f}",
            f"{r.theta[1]:.0f}",
            f"{r.reference[0] / 1e3:.1f}",
            f"{r.reference[1]:.3f}",
            f"p_im {x[0] / 1e3:.1f} kPa\np_em {x[1] / 1e3:.1f} kPa\n"
            f"W_c {x[2]:.4f} kg/s\nF_egr {x[3]:.4f}",
            "\n".join(f"{v:.2f}" for v in r.u_ss),
        )
    console.print(table)


def _model_table(regions: tuple[Region, ...], console: Console) -> None:
    from rich.table import Table

    table = Table(
        title="Discrete linear models, Ts = 20 ms (deviations: Pa, Pa, kg/s, -; inputs %)",
        show_lines=True,
    )
    for col in ("#", "A", "B", "|poles|"):
        table.add_column(col, justify="right")
    for r in regions:
        poles = "  ".join(f"{abs(p):.4f}" for p in r.model.poles)
        table.add_row(str(r.index), _matrix(r.model.A), _matrix(r.model.B), poles)
    console.print(table)


@plant_app.command("regions")
def regions(
    references: Annotated[
        Path | None,
        typer.Option("--references", help="Reference-map JSON (default: the packaged map)."),
    ] = None,
    models: Annotated[bool, typer.Option(help="Also print each region's A and B.")] = True,
) -> None:
    """Print the 12 regions: θ, reference, feedforward (x_r*, u_r*) and the linear model."""
    from rich.console import Console

    from mpctune.errors import MpctuneError
    from mpctune.plant import ReferenceMap, build_regions, default_regions

    console = Console()
    try:
        if references is None:
            region_set = default_regions()
        else:
            region_set = build_regions(ReferenceMap.load(references))
    except (MpctuneError, OSError) as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from None
    _region_table(region_set.regions, console)
    if models:
        _model_table(region_set.regions, console)


@plant_app.command("references")
def references_export(
    out: Annotated[Path, typer.Argument(help="Where to write the reference-map JSON.")],
    recompute: Annotated[
        bool, typer.Option(help="Recompute (steady states at u_nom) instead of copying.")
    ] = False,
) -> None:
    """Write the default reference map as JSON, to edit and pass back with --references."""
    from mpctune.plant import default_reference_map, nominal_reference_map

    ref_map = nominal_reference_map() if recompute else default_reference_map()
    try:
        ref_map.save(out)
    except OSError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from None
    typer.echo(f"wrote {ref_map.n_e.size} x {ref_map.u_delta.size} reference map to {out}")


@plant_app.command("eudc")
def eudc(
    dt: Annotated[float, typer.Option(help="Sample time [s].")] = 0.02,
) -> None:
    """Summarise the EUDC truck profile: duration, speed, engine speed and fuel ranges."""
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from mpctune.errors import MpctuneError
    from mpctune.plant import default_regions, eudc_profile

    try:
        profile = eudc_profile(dt)
    except MpctuneError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(code=1) from None
    table = Table(title=f"EUDC, 12 t truck ({profile.t.size} samples every {dt:g} s)")
    for col in ("signal", "min", "median", "max"):
        table.add_column(col, justify="right")
    for name, values in (
        ("vehicle speed km/h", profile.speed_kmh),
        ("engine speed rpm", profile.n_e),
        ("fuel mg/cycle", profile.u_delta),
        ("engine torque N m", profile.torque),
    ):
        low, mid, high = (f"{v:.1f}" for v in (values.min(), np.median(values), values.max()))
        table.add_row(name, low, mid, high)
    console = Console()
    console.print(table)
    region_set = default_regions()
    counts = np.bincount(
        [region_set.nearest_index(theta) for theta in profile.theta], minlength=len(region_set)
    )
    shares = ", ".join(f"{k}: {100 * c / counts.sum():.0f}%" for k, c in enumerate(counts))
    console.print(f"time share per nearest region: {shares}")
    console.print(f"fuel cut: {100 * np.mean(profile.torque < 0):.0f}% of the time")


def register(app: typer.Typer) -> None:
    """Add the ``plant`` command group to the root app."""
    app.add_typer(plant_app, name="plant")
