"""Cost models and tuned controller sets (JSON, MATLAB ``.mat``, step responses, cycle)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Response

from mpctune.api import schemas, serializers
from mpctune.api.deps import AnyUser, PathId, StoreDep
from mpctune.api.errors import ApiError
from mpctune.api.model_report import cost_model_detail
from mpctune.api.routers import ERROR_RESPONSES
from mpctune.labelling import model_report
from mpctune.store import Store

JSON = dict[str, Any]

router = APIRouter(responses=ERROR_RESPONSES)


@router.get("/cost-models", response_model=list[schemas.CostModelSummary], tags=["cost models"])
def list_cost_models(store: StoreDep, _: AnyUser) -> list[schemas.CostModelSummary]:
    """Trained cost models, newest first."""
    return [serializers.cost_model_summary(r) for r in store.cost_models.list()]


@router.get(
    "/cost-models/{cost_model_id}", response_model=schemas.CostModelDetail, tags=["cost models"]
)
def get_cost_model(cost_model_id: PathId, store: StoreDep, _: AnyUser) -> schemas.CostModelDetail:
    """Metrics, provenance, predicted vs given grades, raters and their agreement."""
    record = store.cost_models.get(cost_model_id)
    return cost_model_detail(record, model_report(store, record))


@router.get("/controllers", response_model=list[schemas.ControllerSummary], tags=["controllers"])
def list_controllers(store: StoreDep, _: AnyUser) -> list[schemas.ControllerSummary]:
    """Tuned controller sets, newest first, each with its latest verdict."""
    latest = store.validations.latest_per_set()
    return [
        serializers.controller_summary(r, latest.get(r.id)) for r in store.controller_sets.list()
    ]


@router.get(
    "/controllers/{controller_set_id}.mat",
    response_class=Response,
    responses={200: {"content": {"application/x-matlab-data": {}}}},
    tags=["controllers"],
)
def get_controller_mat(controller_set_id: PathId, store: StoreDep, _: AnyUser) -> Response:
    """The controller set as a MATLAB file (P 4×4×k, Q 4×4×k, R 3×3×k, theta k×2, scores,
    the latest verdict and per-plant comparison figures)."""
    record = store.controller_sets.get(controller_set_id)
    return Response(
        serializers.controller_mat(record, store.validations.latest(controller_set_id)),
        media_type="application/x-matlab-data",
        headers={
            "Content-Disposition": f'attachment; filename="controller_{controller_set_id}.mat"'
        },
    )


@router.get(
    "/controllers/{controller_set_id}.dcm",
    response_class=Response,
    responses={200: {"content": {"text/plain": {}}}},
    tags=["controllers"],
)
def get_controller_dcm(controller_set_id: PathId, store: StoreDep, _: AnyUser) -> Response:
    """The controller set as an ASAM DCM 2.0 file (P, Q, R and theta per region)."""
    from mpctune.api.dcm import controller_dcm

    return Response(
        controller_dcm(store.controller_sets.get(controller_set_id)),
        media_type="text/plain; charset=utf-8",
        headers={
            "Content-Disposition": f'attachment; filename="controller_{controller_set_id}.dcm"'
        },
    )


@router.get(
    "/controllers/{controller_set_id}",
    response_model=schemas.ControllerDetail,
    tags=["controllers"],
)
def get_controller(
    controller_set_id: PathId, store: StoreDep, _: AnyUser
) -> schemas.ControllerDetail:
    """Per-region P, Q, R with eigenvalues and scores, provenance, the latest verdict and
    the list of validations."""
    record = store.controller_sets.get(controller_set_id)
    return serializers.controller_detail(record, store.validations.list(controller_set_id))


@router.get(
    "/controllers/{controller_set_id}/validations",
    response_model=list[schemas.ValidationSummary],
    tags=["controllers"],
)
def list_validations(
    controller_set_id: PathId, store: StoreDep, _: AnyUser
) -> list[schemas.ValidationSummary]:
    """Every validation of the set, newest first (plants and verdict)."""
    store.controller_sets.get(controller_set_id)  # 404 for an unknown set
    return [serializers.validation_summary(v) for v in store.validations.list(controller_set_id)]


@router.get(
    "/controllers/{controller_set_id}/validations/{validation_id}",
    response_model=schemas.ValidationDetail,
    tags=["controllers"],
)
def get_validation(
    controller_set_id: PathId,
    validation_id: PathId,
    store: StoreDep,
    _: AnyUser,
    include_series: bool = False,
) -> schemas.ValidationDetail:
    """One validation: verdict, per-plant figures (and plot series with include_series)."""
    record = store.validations.get(validation_id, controller_set_id=controller_set_id)
    return serializers.validation_detail(record, include_series=include_series)


@router.get(
    "/controllers/{controller_set_id}/responses",
    response_model=schemas.Responses,
    tags=["controllers"],
)
def get_responses(
    controller_set_id: PathId,
    store: StoreDep,
    _: AnyUser,
    region: Annotated[int | None, Query(ge=0, le=11)] = None,
    plant: Annotated[str | None, Query(max_length=64)] = None,
) -> schemas.Responses:
    """Step responses of one region (default: the lowest stored), default against tuned
    weights (and the previous set's, if compared).

    Without ``plant``: the tune job's responses on the design model.  With ``plant``: the
    newest validation on that plant (422 for a plant name that is not a named plant, 404
    when no validation ran on it).
    """
    record = store.controller_sets.get(controller_set_id)
    if plant is None:
        stored, validation_id = record.responses or {}, None
        if not stored:
            raise ApiError(404, f"controller set {controller_set_id} has no stored step responses")
    else:
        stored, validation_id = _validated_responses(store, controller_set_id, plant)
    key = str(region) if region is not None else min(stored, key=int)
    if key not in stored:
        raise ApiError(404, f"region {region} has no stored step response")
    entry = stored[key]
    return schemas.Responses(
        region=int(key),
        t=entry["t"],
        reference=entry.get("reference"),
        default=entry["default"],
        tuned=entry["tuned"],
        previous=entry.get("previous"),
        plant=plant or "airpath4",
        validation_id=validation_id,
        regions=sorted(int(k) for k in stored),
    )


def _validated_responses(store: Store, controller_set_id: int, plant: str) -> tuple[JSON, int]:
    """The step-response series on ``plant`` of the newest validation that has them."""
    from mpctune.plant.plantset import NAMED_PLANTS

    if plant not in NAMED_PLANTS:
        raise ApiError(
            422, f"plant: unknown plant {plant!r}; named plants are {list(NAMED_PLANTS)}"
        )
    for summary in store.validations.list(controller_set_id):
        if plant in summary.plants:
            full = store.validations.get(summary.id)
            stored = ((full.series or {}).get("responses") or {}).get(plant) or {}
            if stored:
                return stored, full.id
    raise ApiError(404, f"controller set {controller_set_id} has no validation on plant {plant}")


@router.get(
    "/controllers/{controller_set_id}/cycle", response_model=schemas.Cycle, tags=["controllers"]
)
def get_cycle(
    controller_set_id: PathId,
    store: StoreDep,
    _: AnyUser,
    plant: Annotated[str | None, Query(max_length=64)] = None,
) -> schemas.Cycle:
    """The tuned set's EUDC series of the newest validation that ran the cycle (on ``plant``
    if given, else its first plant), with the default weights' run; the old single slot
    for sets validated before validations were kept (404 until a validation ran the EUDC).
    """
    record = store.controller_sets.get(controller_set_id)
    for summary in store.validations.list(controller_set_id):
        if summary.summary.get("legacy") or (plant is not None and plant not in summary.plants):
            continue
        full = store.validations.get(summary.id)
        cycles = (full.series or {}).get("cycles") or {}
        name = plant or next((p for p in full.plants if p in cycles), None)
        if name is None or name not in cycles:
            continue
        c = cycles[name]
        eudc = full.summary["per_plant"][name]["eudc"] or {}
        default = c.get("default")
        return schemas.Cycle(
            t=c["t"],
            boost=c["tuned"]["boost"],
            boost_ref=c["boost_ref"],
            egr=c["tuned"]["egr"],
            egr_ref=c["egr_ref"],
            tracking=eudc.get("tuned") or {},
            plant=name,
            validation_id=full.id,
            default=None if default is None else {**default, "tracking": eudc.get("default")},
        )
    v = record.validation
    if v is None or (plant is not None and v.get("plant", "airpath4") != plant):
        where = "" if plant is None else f" on plant {plant}"
        raise ApiError(404, f"controller set {controller_set_id} has no EUDC validation{where}")
    return schemas.Cycle(
        t=v["t"],
        boost=v["boost"],
        boost_ref=v["boost_ref"],
        egr=v["egr"],
        egr_ref=v["egr_ref"],
        tracking=v.get("tracking", {}),
        plant=v.get("plant"),
    )
