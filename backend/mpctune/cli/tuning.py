"""``mpctune tune``: tune P, Q, R of the regions on a saved cost model or a calibrator's cost.

The tuned weights are written as JSON mapping region indices (``"0"`` … ``"11"``) to
``{"P", "Q", "R"}`` — the format ``mpctune sim step --weights`` reads — with a
``"_summary"`` entry (scores, preset, seed, provenance) beside them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer


def _parse_regions(text: str | None, n: int) -> list[int]:
    if not text:
        return list(range(n))
    try:
        chosen = sorted({int(part) for part in text.split(",") if part.strip()})
    except ValueError as exc:
        raise typer.BadParameter(f"regions must be comma-separated integers, got {text!r}") from exc
    if not chosen or chosen[0] < 0 or chosen[-1] >= n:
        raise typer.BadParameter(f"regions must lie in 0..{n - 1}")
    return chosen


def _objective(cost_model: Path | None, calibrator: str | None, penalty: float, plant: str) -> Any:
    from mpctune.costmodel import CostModel
    from mpctune.expert import CALIBRATORS
    from mpctune.tuning import FeatureCost, LearnedCost

    if (cost_model is None) == (calibrator is None):
        raise typer.BadParameter("give exactly one of --cost-model and --calibrator")
    if cost_model is not None:
        model = CostModel.load(cost_model)
        return LearnedCost(model=model, uncertainty_penalty=penalty, plant=plant)
    if calibrator not in CALIBRATORS:
        raise typer.BadParameter(f"unknown calibrator {calibrator!r}; known: {sorted(CALIBRATORS)}")
    cal = CALIBRATORS[calibrator]
    return FeatureCost(cost=cal.true_badness, name=cal.name, plant=plant)


def tune_command(
    cost_model: Annotated[
        Path | None, typer.Option("--cost-model", help="Saved cost model (CostModel.save).")
    ] = None,
    calibrator: Annotated[
        str | None, typer.Option(help="Tune on this simulated calibrator's true cost instead.")
    ] = None,
    preset: Annotated[str, typer.Option(help="default, paper, cmaes or random.")] = "default",
    seed: Annotated[int, typer.Option(help="Root seed (same seed, same result).")] = 0,
    regions: Annotated[str | None, typer.Option(help="Comma-separated indices; all.")] = None,
    initial_points: Annotated[int | None, typer.Option(help="Override n_initial.")] = None,
    iterations: Annotated[int | None, typer.Option(help="Override iterations.")] = None,
    uncertainty_penalty: Annotated[float, typer.Option(help="κ on ensemble spread.")] = 0.0,
    plant: Annotated[str, typer.Option(help="airpath4 or wahlstrom.")] = "airpath4",
    workers: Annotated[int, typer.Option(help="Worker processes.")] = 2,
    out: Annotated[Path, typer.Option(help="Output JSON file.")] = Path("tuned_weights.json"),
) -> None:
    """Tune the regions' MPC weights and write them to a JSON file."""
    from mpctune.errors import MpctuneError
    from mpctune.plant import default_regions
    from mpctune.tuning import get_preset, tune_regions

    overrides: dict[str, Any] = {}
    if initial_points is not None:
        overrides["n_initial"] = initial_points
    if iterations is not None:
        overrides["iterations"] = iterations
    try:
        all_regions = default_regions().regions
        chosen = [all_regions[i] for i in _parse_regions(regions, len(all_regions))]
        objective = _objective(cost_model, calibrator, uncertainty_penalty, plant)
        run = tune_regions(
            chosen,
            objective,
            preset=get_preset(preset, **overrides),
            seed=seed,
            n_workers=workers,
            progress=_printer(),
        )
    except MpctuneError as exc:
        raise typer.BadParameter(str(exc)) from exc
    payload: dict[str, Any] = {str(r.region_index): r.weights.to_dict() for r in run.regions}
    payload["_summary"] = [
        {k: v for k, v in r.to_dict().items() if k not in ("P", "Q", "R")} for r in run.regions
    ]
    out.write_text(json.dumps(payload, indent=1), encoding="utf-8")
    for r in run.regions:
        typer.echo(
            f"region {r.region_index:2d}: default {r.default_cost:.3f} → tuned {r.cost:.3f} "
            f"({r.evaluations} evaluations)"
        )
    typer.echo(f"wrote {out} ({run.evaluations} evaluations, {run.wall_s:.1f} s)")


def _printer() -> Any:
    def report(region: int, iteration: int, best: float) -> None:
        if iteration == 0:
            typer.echo(f"region {region:2d}: initial batch best {best:.3f}")

    return report


def register(app: typer.Typer) -> None:
    """Add ``mpctune tune`` to the root app."""
    app.command("tune")(tune_command)
