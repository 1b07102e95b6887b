"""The grading rubric: what grades 0, 3, 5, 7 and 10 mean for boost and EGR (admin-editable).

Stored in the database's ``app_values`` table under ``rubric`` (migration 0005), so every API
process of a deployment serves the same one; an admin replaces it with ``PUT /rubric``.
Until one is saved the built-in anchors below are served.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field, StringConstraints, ValidationError

from mpctune.api.deps import Admin, AnyUser, StoreDep
from mpctune.api.errors import ApiError
from mpctune.api.routers import ERROR_RESPONSES
from mpctune.store import Store

router = APIRouter(responses=ERROR_RESPONSES, tags=["rubric"])

#: The grades every output must describe.
ANCHOR_GRADES = ("0", "3", "5", "7", "10")
AnchorText = Annotated[str, StringConstraints(min_length=1, max_length=600, strip_whitespace=True)]


class Rubric(BaseModel):
    """Anchor examples per output: grade ("0", "3", "5", "7", "10") → what it looks like."""

    model_config = ConfigDict(extra="forbid")

    boost: dict[str, AnchorText] = Field(description="Boost pressure anchors by grade.")
    egr: dict[str, AnchorText] = Field(description="EGR rate anchors by grade.")
    overall: AnchorText = Field(description="How the two outputs combine into one grade.")
    updated_by: str | None = Field(default=None, description="Admin who saved it last.")


DEFAULT_RUBRIC = Rubric(
    boost={
        "0": "Unusable: oscillates, stalls far from the reference or never enters the band.",
        "3": "Poor: overshoot above ~15 % or a dip below the start, settles after 3 s.",
        "5": "Acceptable: overshoot 5–10 %, settles in 1.5–3 s, small steady-state error.",
        "7": "Good: overshoot under 5 %, settles within ~1.5 s, no visible offset.",
        "10": "Ideal: fast, no overshoot or dip, on the reference within ~1 s.",
    },
    egr={
        "0": "Unusable: oscillates or stays far from the reference (error above 5 %).",
        "3": "Poor: overshoot above ~30 % or slow (settles after 3 s), clear offset.",
        "5": "Acceptable: overshoot 10–20 %, settles in 1.5–3 s.",
        "7": "Good: overshoot under 10 %, settles within ~1.5 s, no offset.",
        "10": "Ideal: fast and well damped, no offset, quiet actuators.",
    },
    overall=(
        "Grade the pair as a calibrator would sign it off: the worse output limits the grade; "
        "a failure of either output (oscillation, stall, no settling) is 0–2."
    ),
)


RUBRIC_KEY = "rubric"


def load_rubric(store: Store) -> Rubric:
    """The stored rubric, or :data:`DEFAULT_RUBRIC` when none was saved."""
    stored = store.app_values.get(RUBRIC_KEY)
    if stored is None:
        return DEFAULT_RUBRIC
    try:
        return Rubric.model_validate(stored.value)
    except ValidationError as exc:  # written by an older rubric schema
        raise ApiError(503, f"the stored rubric is unreadable: {exc}") from exc


def _check_anchors(rubric: Rubric) -> None:
    for name in ("boost", "egr"):
        grades = getattr(rubric, name)
        if not _numeric(grades) or sorted(grades, key=float) != list(ANCHOR_GRADES):
            raise ApiError(
                422, f"{name}: anchors for exactly the grades {', '.join(ANCHOR_GRADES)}"
            )


def _numeric(grades: dict[str, str]) -> bool:
    try:
        [float(g) for g in grades]
    except ValueError:
        return False
    return True


@router.get("/rubric", response_model=Rubric)
def get_rubric(store: StoreDep, user: AnyUser) -> Rubric:
    """The grading rubric with anchor examples (everyone who grades)."""
    return load_rubric(store)


@router.put("/rubric", response_model=Rubric)
def put_rubric(body: Rubric, store: StoreDep, user: Admin) -> Rubric:
    """Replace the rubric (admin); every grader sees it on the next page load."""
    _check_anchors(body)
    saved = body.model_copy(update={"updated_by": user.name})
    store.app_values.put(RUBRIC_KEY, saved.model_dump(), user_id=user.id)
    return saved
