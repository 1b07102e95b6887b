"""Labelling: next item, pairs, grades (idempotent), undo, skip, comparisons, export."""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated

from fastapi import APIRouter, BackgroundTasks, Query, Response
from fastapi.responses import PlainTextResponse

from mpctune import labelling
from mpctune.api import schemas, serializers
from mpctune.api.deps import AnyUser, PathId, StoreDep
from mpctune.api.errors import ApiError
from mpctune.api.routers import ERROR_RESPONSES
from mpctune.store import LabelKind, Store, TrajectoryRecord, UserRecord

router = APIRouter(responses=ERROR_RESPONSES, tags=["labelling"])
# What a spreadsheet takes for the start of a formula (or, tab and CR, for a cell break
# that hides one): a cell starting so is prefixed with a quote and shown as text.
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


def neutralise_cell(text: str) -> str:
    """``text`` safe to open in a spreadsheet: ``'`` prefixed if it could start a formula.

    Examples
    --------
    >>> neutralise_cell("=HYPERLINK(1)")
    "'=HYPERLINK(1)"
    >>> neutralise_cell("grade-7")
    'grade-7'
    """
    return "'" + text if text.startswith(FORMULA_STARTS) else text


RegionQuery = Annotated[int | None, Query(ge=0, le=11, description="Operating region 0..11.")]
MAX_EXCLUDE = 100
# Up to MAX_EXCLUDE comma-separated ids (what _exclude_ids accepts), so the schema says it.
EXCLUDE_PATTERN = r"^\s*(\d{1,12}\s*(,\s*\d{1,12}\s*){0,99},?)?$"
ExcludeQuery = Annotated[
    str | None,
    Query(
        max_length=1400,
        pattern=EXCLUDE_PATTERN,
        description=f"Up to {MAX_EXCLUDE} comma-separated trajectory ids not to return now.",
    ),
]

SessionQuery = Annotated[
    str | None,
    Query(
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_-]+$",
        description="The client session asking (e.g. one browser tab): responses leased to it "
        "may be handed to it again, never to the caller's other sessions.",
    ),
]


def _progress(store: Store, user: UserRecord) -> labelling.LabellingProgress:
    return labelling.progress(store, user_id=user.id)


def _rank(store: Store) -> None:
    """Rank the pool for the latest cost model after the response was sent (the worker
    does it after train and generate jobs; this covers a model or pool stored otherwise).
    One ranking at a time per process: a request arriving meanwhile does not queue another."""
    labelling.ensure_ranking(store, wait=False)


def _with_measured(store: Store, item: schemas.Item, trajectory: TrajectoryRecord) -> None:
    """Attach a bench run's measured (not denoised) outputs to its item's series."""
    trace = labelling.measured(store, trajectory)
    if trace is not None:
        item.series.y1_measured, item.series.y2_measured = trace


def _with_settling(item: schemas.Item, trajectory: TrajectoryRecord) -> schemas.Item:
    """Attach the feature code's settling bands (what the plots draw) to an item."""
    item.settling = [
        schemas.SettlingBand.model_construct(
            output=b.output,
            centre=b.centre,
            half_width=b.half_width,
            tail_start=b.tail_start,
            steady_state_error=b.steady_state_error,
        )
        for b in labelling.settling(trajectory)
    ]
    return item


def _exclude_ids(text: str | None) -> list[int]:
    if not text:
        return []
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if len(parts) > MAX_EXCLUDE or not all(p.isdigit() and len(p) <= 12 for p in parts):
        raise ApiError(422, f"exclude: up to {MAX_EXCLUDE} comma-separated trajectory ids")
    ids = [int(p) for p in parts]
    if any(i > schemas.MAX_ID for i in ids):  # beyond a database integer (500 on PostgreSQL)
        raise ApiError(422, f"exclude: trajectory ids are at most {schemas.MAX_ID}")
    return ids


@router.get(
    "/labelling/next",
    response_model=schemas.Item,
    responses={204: {"description": "Nothing left to grade"}},
)
def next_item(
    store: StoreDep,
    user: AnyUser,
    background: BackgroundTasks,
    region: RegionQuery = None,
    exclude: ExcludeQuery = None,
    session: SessionQuery = None,
) -> schemas.Item | Response:
    """The trajectory this calibrator should grade next (active learning), or 204.

    The item is leased to the caller's ``session`` for a while: their other sessions get
    other items (a caller naming no session is never handed again what it holds).
    """
    found = labelling.next_item(
        store, user_id=user.id, region=region, exclude=_exclude_ids(exclude), session=session
    )
    if found is None:
        return Response(status_code=204)
    if found.ranking_due:
        background.add_task(_rank, store)
    item = serializers.item(found.trajectory, probe=found.probe, progress=found.progress)
    _with_settling(item, found.trajectory)
    _with_measured(store, item, found.trajectory)
    # Already a validated Item: serialise once instead of re-validating (hot path).
    return Response(item.model_dump_json(), media_type="application/json")


@router.get(
    "/labelling/pair",
    response_model=schemas.Pair,
    responses={204: {"description": "No pair left to compare"}},
)
def next_pair(
    store: StoreDep, user: AnyUser, region: RegionQuery = None, exclude: ExcludeQuery = None
) -> schemas.Pair | Response:
    """Two trajectories of one region to compare (neither in ``exclude``), or 204."""
    pair = labelling.next_pair(store, user_id=user.id, region=region, exclude=_exclude_ids(exclude))
    if pair is None:
        return Response(status_code=204)
    progress = _progress(store, user)
    a, b = (_with_settling(serializers.item(t, probe=False, progress=progress), t) for t in pair)
    for item, t in zip((a, b), pair, strict=True):
        _with_measured(store, item, t)
    return schemas.Pair(a=a, b=b)


@router.get("/labelling/trajectories/{trajectory_id}", response_model=schemas.Item)
def trajectory_item(trajectory_id: PathId, store: StoreDep, user: AnyUser) -> Response:
    """One trajectory as a gradable item (to review or re-grade one of the caller's labels)."""
    trajectory = labelling.trajectory(store, trajectory_id)
    item = serializers.item(trajectory, probe=False, progress=_progress(store, user))
    _with_settling(item, trajectory)
    _with_measured(store, item, trajectory)
    return Response(item.model_dump_json(), media_type="application/json")


@router.post(
    "/labels",
    status_code=201,
    response_model=schemas.Label,
    responses={200: {"model": schemas.Label, "description": "Same key again: the stored label"}},
)
def submit_label(
    body: schemas.LabelIn, store: StoreDep, user: AnyUser, response: Response
) -> schemas.Label:
    """Grade a trajectory: 201 the first time, 200 for a repeat of the same key and content.

    409 for a second grade of a trajectory the caller graded already, unless it was handed
    to them again as a repeated probe (``probe: true`` in ``/labelling/next``).
    """
    record, created = labelling.grade(
        store,
        user_id=user.id,
        trajectory_id=body.trajectory_id,
        grade=body.grade,
        client_key=body.client_key,
        time_taken_ms=body.time_taken_ms,
    )
    if not created:
        response.status_code = 200
    return serializers.label(record)


@router.delete("/labels/{label_id}", status_code=204, response_class=Response)
def delete_label(label_id: PathId, store: StoreDep, user: AnyUser) -> Response:
    """Undo one of the caller's own labels (once: a repeated or concurrent undo is a 404).

    The label is kept, marked undone, for models trained on it and the audit trail.
    """
    labelling.undo(store, label_id=label_id, user_id=user.id)
    return Response(status_code=204)


@router.post("/labels/skip", status_code=204, response_class=Response)
def skip(body: schemas.SkipIn, store: StoreDep, user: AnyUser) -> Response:
    """Do not show this trajectory to the caller again."""
    labelling.skip(store, user_id=user.id, trajectory_id=body.trajectory_id)
    return Response(status_code=204)


@router.post(
    "/comparisons",
    status_code=201,
    response_model=schemas.ComparisonOut,
    responses={200: {"model": schemas.ComparisonOut, "description": "Same key again"}},
)
def submit_comparison(
    body: schemas.ComparisonIn, store: StoreDep, user: AnyUser, response: Response
) -> schemas.ComparisonOut:
    """Record which of two trajectories is better (idempotent by client key)."""
    record, created = labelling.compare(
        store,
        user_id=user.id,
        a_id=body.a_id,
        b_id=body.b_id,
        outcome=body.outcome,
        client_key=body.client_key,
        verdicts=None if body.verdicts is None else {k: v for k, v in body.verdicts.items()},
    )
    if not created:
        response.status_code = 200
    out = serializers.comparison(record)
    out.verdicts = record.verdicts
    return out


@router.get(
    "/labels",
    response_model=list[schemas.Label],
    responses={200: {"content": {"text/csv": {"schema": {"type": "string"}}}}},
)
def list_labels(
    store: StoreDep,
    user: AnyUser,
    format: Annotated[str, Query(pattern="^(json|csv)$")] = "json",
    user_id: Annotated[int | None, Query(ge=1, le=schemas.MAX_ID)] = None,
    kind: Annotated[str | None, Query(pattern="^(human|synthetic)$")] = None,
) -> list[schemas.Label] | Response:
    """Labels as JSON or CSV; engineers see everyone's, calibrators their own."""
    records = labelling.visible_labels(
        store, viewer=user, user_id=user_id, kind=None if kind is None else LabelKind(kind)
    )
    if format == "csv":
        safe = [replace(r, client_key=neutralise_cell(r.client_key)) for r in records]
        return PlainTextResponse(
            serializers.labels_csv(safe),
            media_type="text/csv",
            headers={"Content-Disposition": 'attachment; filename="labels.csv"'},
        )
    return [serializers.label(r) for r in records]
