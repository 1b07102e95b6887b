"""``mpctune demo``: the whole framework through a local service, with a summary and report."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def demo(
    quick: Annotated[bool, typer.Option("--quick", help="Small budgets (CI).")] = False,
    calibrator: Annotated[str, typer.Option(help="Simulated calibrator preset.")] = "balanced",
    seed: Annotated[int, typer.Option(help="Seed of every job and of the grading noise.")] = 0,
    workers: Annotated[int, typer.Option(help="Local worker processes.")] = 2,
    report: Annotated[Path, typer.Option(help="HTML report to write.")] = Path("mpctune-demo.html"),
    workspace: Annotated[
        Path | None, typer.Option(help="Keep the service's database here (default: temporary).")
    ] = None,
    require_all_improved: Annotated[
        bool,
        typer.Option(help="Exit 1 unless every region beats the default under the true cost."),
    ] = False,
) -> None:
    """Generate, grade (simulated calibrator, active learning), train, tune, validate."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn
    from rich.table import Table

    from mpctune.demo import DemoConfig, run_demo
    from mpctune.demo.report import write_report

    make = DemoConfig.quick if quick else DemoConfig
    config = make(calibrator=calibrator, seed=seed, workers=workers)
    console = Console()
    bars: dict[str, TaskID] = {}
    with Progress(
        TextColumn("{task.description:<9}"),
        BarColumn(),
        TextColumn("{task.percentage:>5.1f}%"),
        TextColumn("{task.fields[message]}"),
        TimeElapsedColumn(),
        console=console,
    ) as bar:

        def on_progress(stage: str, fraction: float, message: str) -> None:
            if stage not in bars:
                bars[stage] = bar.add_task(stage, total=1.0, message="")
            bar.update(bars[stage], completed=min(max(fraction, 0.0), 1.0), message=message[:60])

        result = run_demo(config, workspace=workspace, progress=on_progress)
    table = Table(title=f"Tuned vs default under the true cost of '{calibrator}' (lower is better)")
    for col in ("region", "n_e [rpm]", "u_δ [mg]", "default", "tuned", "gain"):
        table.add_column(col, justify="right")
    for s in result.scores:
        table.add_row(
            str(s.region),
            f"{s.theta[0]:.0f}",
            f"{s.theta[1]:.0f}",
            f"{s.default:.3f}",
            f"{s.tuned:.3f}",
            f"{s.gain:+.3f}",
        )
    console.print(table)
    if result.tracking:
        console.print("EUDC tracking:", result.tracking)
    console.print(f"report: {write_report(result, report)}")
    print(result.headline())
    if require_all_improved and result.regions_improved < len(result.scores):
        raise typer.Exit(code=1)


def register(app: typer.Typer) -> None:
    """Add ``demo`` to the ``mpctune`` app."""
    app.command("demo")(demo)
