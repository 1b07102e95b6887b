"""Named plants and plant sets (``/plants``): what tune and validate jobs may name."""

from __future__ import annotations

from fastapi import APIRouter

from mpctune.api import schemas
from mpctune.api.deps import AnyUser
from mpctune.api.routers import ERROR_RESPONSES

router = APIRouter(responses=ERROR_RESPONSES)


def _set_description(names: list[str], aggregate: str, quantile: float, guard: bool) -> str:
    rule = f"the {quantile:g} quantile" if aggregate == "quantile" else aggregate
    text = f"{len(names)} plant(s) ({', '.join(names)}), costs combined by {rule}"
    return text + ("; no plant may get worse than with the default weights" if guard else "")


@router.get("/plants", response_model=schemas.Plants, tags=["plants"])
def list_plants(_: AnyUser) -> schemas.Plants:
    """Named plants (with their lags, delays and parameter scales) and named plant sets."""
    from mpctune.jobs.params import DEFAULT_VALIDATION_PLANTS
    from mpctune.jobs.verdict import HIGH_FIDELITY_PLANT
    from mpctune.plant.plantset import NAMED_PLANT_SETS, NAMED_PLANTS

    plants = [
        schemas.PlantOut(name=p.name, base=p.base, description=p.description, spec=p.to_dict())
        for p in NAMED_PLANTS.values()
    ]
    sets = [
        schemas.PlantSetOut(
            name=name,
            plants=list(s.names),
            aggregate=s.aggregate,
            quantile=s.quantile,
            guard=s.guard,
            description=_set_description(list(s.names), s.aggregate, s.quantile, s.guard),
        )
        for name, s in NAMED_PLANT_SETS.items()
    ]
    return schemas.Plants(
        plants=plants,
        plant_sets=sets,
        validation_default=list(DEFAULT_VALIDATION_PLANTS),
        higher_fidelity=HIGH_FIDELITY_PLANT,
    )
