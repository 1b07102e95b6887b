"""What calibrators give: grades, skips, undo, comparisons; who may read whose labels; and
the settling bands an item is shown with (the feature code's own, so plot and features agree).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING

from mpctune.errors import InvalidInputError, PermissionDeniedError
from mpctune.store import (
    ComparisonRecord,
    LabelKind,
    LabelRecord,
    Outcome,
    Role,
    Store,
    TrajectoryRecord,
    UserRecord,
)

if TYPE_CHECKING:
    from mpctune.features.settling import SettlingBand


def grade(
    store: Store,
    *,
    user_id: int,
    trajectory_id: int,
    grade: float,
    client_key: str,
    time_taken_ms: int | None = None,
) -> tuple[LabelRecord, bool]:
    """Store a grade 0–10 once per (user, client key); the label and whether it is new.

    Raises
    ------
    ConflictError
        The key was used for another label, or the user graded this response already and it
        was not handed back to them as a repeated probe.
    NotFoundError, InvalidInputError
        No such trajectory; a grade, key or time out of range.
    """
    return store.labels.add(
        user_id=user_id,
        trajectory_id=trajectory_id,
        grade=grade,
        client_key=client_key,
        time_taken_ms=time_taken_ms,
    )


def undo(store: Store, *, label_id: int, user_id: int) -> LabelRecord:
    """Undo one of ``user_id``'s own labels, once (kept, marked undone, audited).

    Raises
    ------
    NotFoundError
        No such label, or undone already (also for the losers of a concurrent undo).
    PermissionDeniedError
        The label is another user's.
    """
    return store.labels.delete(label_id, user_id=user_id, by=user_id)


def skip(store: Store, *, user_id: int, trajectory_id: int) -> None:
    """Never show ``trajectory_id`` to this user again (idempotent)."""
    store.labels.skip(user_id=user_id, trajectory_id=trajectory_id)


def compare(
    store: Store,
    *,
    user_id: int,
    a_id: int,
    b_id: int,
    outcome: Outcome | str,
    client_key: str,
    verdicts: Mapping[str, str] | None = None,
) -> tuple[ComparisonRecord, bool]:
    """Store which of two responses is better (per output too, with ``verdicts``), once per
    (user, client key); the comparison and whether it is new."""
    return store.comparisons.add(
        user_id=user_id,
        a_id=a_id,
        b_id=b_id,
        outcome=outcome,
        client_key=client_key,
        verdicts=verdicts,
    )


def visible_labels(
    store: Store, *, viewer: UserRecord, user_id: int | None = None, kind: LabelKind | None = None
) -> list[LabelRecord]:
    """Live labels ``viewer`` may read: engineers everyone's (or ``user_id``'s), calibrators
    only their own.

    Raises
    ------
    PermissionDeniedError
        A calibrator asked for another user's labels.
    """
    if not viewer.role.allows(Role.ENGINEER):
        if user_id is not None and user_id != viewer.id:
            raise PermissionDeniedError("calibrators can only list their own labels")
        user_id = viewer.id
    return store.labels.list(user_id=user_id, kind=kind)


def trajectory(store: Store, trajectory_id: int) -> TrajectoryRecord:
    """One stored response to show (to review or re-grade one's own label).

    Raises
    ------
    NotFoundError
        No such trajectory.
    """
    return store.trajectories.get(trajectory_id)


def measured(store: Store, trajectory: TrajectoryRecord) -> list[list[float]] | None:
    """A bench run's measured outputs before denoising (normalised, on the trajectory's
    grid; :func:`mpctune.store.bench_runs.measured_trace`), None for any other response."""
    from mpctune.store.bench_runs import measured_trace
    from mpctune.store.records import TrajectorySource

    if trajectory.source is not TrajectorySource.BENCH:
        return None
    return measured_trace(store, trajectory.id)


def settling(trajectory: TrajectoryRecord) -> tuple[SettlingBand, ...]:
    """The settling band of each output of ``trajectory``, as its feature set defines it
    (an unregistered set: the default definitions)."""
    from mpctune.features import FeatureParams, feature_set_by_name
    from mpctune.features.settling import settling_bands

    try:
        params = feature_set_by_name(trajectory.feature_set, trajectory.feature_version).params
    except InvalidInputError:
        params = FeatureParams()
    return settling_bands(trajectory.t, trajectory.y_norm, params)
