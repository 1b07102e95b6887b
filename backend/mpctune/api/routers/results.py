"""Cost models and tuned controller sets (JSON, MATLAB ``.mat``, step responses, cycle)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from mpctune.api import schemas, serializers
from mpctune.api.deps import AnyUser, PathId, StoreDep
from mpctune.api.errors import ApiError
from mpctune.api.model_report import cost_model_detail
from mpctune.api.routers import ERROR_RESPONSES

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
    return cost_model_detail(store, store.cost_models.get(cost_model_id))


@router.get("/controllers", response_model=list[schemas.ControllerSummary], tags=["controllers"])
def list_controllers(store: StoreDep, _: AnyUser) -> list[schemas.ControllerSummary]:
    """Tuned controller sets, newest first."""
    return [serializers.controller_summary(r) for r in store.controller_sets.list()]


@router.get(
    "/controllers/{controller_set_id}.mat",
    response_class=Response,
    responses={200: {"content": {"application/x-matlab-data": {}}}},
    tags=["controllers"],
)
def get_controller_mat(controller_set_id: PathId, store: StoreDep, _: AnyUser) -> Response:
    """The controller set as a MATLAB file (P 4×4×k, Q 4×4×k, R 3×3×k, theta k×2, scores)."""
    record = store.controller_sets.get(controller_set_id)
    return Response(
        serializers.controller_mat(record),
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
    """Per-region P, Q, R with eigenvalues and scores, provenance, validation summary."""
    return serializers.controller_detail(store.controller_sets.get(controller_set_id))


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
) -> schemas.Responses:
    """Step responses of one region, default against tuned weights (404 if not stored)."""
    record = store.controller_sets.get(controller_set_id)
    stored = record.responses or {}
    if not stored:
        raise ApiError(404, f"controller set {controller_set_id} has no stored step responses")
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
    )


@router.get(
    "/controllers/{controller_set_id}/cycle", response_model=schemas.Cycle, tags=["controllers"]
)
def get_cycle(controller_set_id: PathId, store: StoreDep, _: AnyUser) -> schemas.Cycle:
    """The drive-cycle validation series (404 until a validate job has run)."""
    record = store.controller_sets.get(controller_set_id)
    if record.validation is None:
        raise ApiError(404, f"controller set {controller_set_id} is not validated yet")
    v = record.validation
    return schemas.Cycle(
        t=v["t"],
        boost=v["boost"],
        boost_ref=v["boost_ref"],
        egr=v["egr"],
        egr_ref=v["egr_ref"],
        tracking=v.get("tracking", {}),
    )
