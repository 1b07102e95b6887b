"""Trajectories to grade: time series and features, arrays stored as float64 bytes."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from mpctune.conventions import N_REGIONS
from mpctune.errors import InvalidInputError, NotFoundError
from mpctune.store import arrays
from mpctune.store.database import Database
from mpctune.store.models import Trajectory
from mpctune.store.records import TrajectoryIn, TrajectoryRecord, TrajectorySource


def _encode_row(item: TrajectoryIn, region_seq: int) -> Trajectory:
    if not 0 <= item.region < N_REGIONS:
        raise InvalidInputError(f"region: must be 0..{N_REGIONS - 1}, got {item.region}")
    try:
        source = TrajectorySource(item.source)
    except ValueError:
        raise InvalidInputError(
            f"source: must be closed_loop, synthetic or bench, got {item.source!r}"
        ) from None
    t = arrays.encode(item.t, shape=(-1,), name="t")
    n = len(t) // 8
    if n < 2:
        raise InvalidInputError("t: needs at least 2 samples")
    return Trajectory(
        region=int(item.region),
        source=source.value,
        weights=item.weights,
        n_samples=n,
        t=t,
        y_norm=arrays.encode(item.y_norm, shape=(n, 2), name="y_norm"),
        y_phys=arrays.encode(item.y_phys, shape=(n, 2), name="y_phys"),
        u=None if item.u is None else arrays.encode(item.u, shape=(n, 3), name="u"),
        reference=arrays.encode(item.reference, shape=(2,), name="reference"),
        y0=arrays.encode(item.y0, shape=(2,), name="y0"),
        feature_set=item.feature_set,
        feature_version=int(item.feature_version),
        features=arrays.encode(item.features, shape=(-1,), name="features"),
        key=item.key,
        job_id=item.job_id,
        n_labels=0,
        region_seq=region_seq,
    )


def trajectory_record(row: Trajectory) -> TrajectoryRecord:
    """The frozen record of an ORM row (store-internal)."""
    n = row.n_samples
    return TrajectoryRecord(
        id=row.id,
        region=row.region,
        source=TrajectorySource(row.source),
        t=arrays.decode(row.t, (n,)),
        y_norm=arrays.decode(row.y_norm, (n, 2)),
        y_phys=arrays.decode(row.y_phys, (n, 2)),
        reference=arrays.decode(row.reference, (2,)),
        y0=arrays.decode(row.y0, (2,)),
        feature_set=row.feature_set,
        feature_version=row.feature_version,
        features=arrays.decode(row.features, (len(row.features) // 8,)),
        u=None if row.u is None else arrays.decode(row.u, (n, 3)),
        weights=row.weights,
        key=row.key,
        job_id=row.job_id,
        n_labels=row.n_labels,
        created_at=row.created_at,
    )


def _next_region_seq(s: Session) -> dict[int, int]:
    rows = s.execute(
        select(Trajectory.region, func.max(Trajectory.region_seq)).group_by(Trajectory.region)
    )
    return {int(region): int(seq) + 1 for region, seq in rows}


class TrajectoryRepository:
    """Trajectories; each gets a per-region sequence number so cold start spreads regions."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def add_many(self, items: Sequence[TrajectoryIn]) -> list[int]:
        """Store trajectories and return their ids, in order.

        Items whose ``key`` is already stored are not duplicated: their stored id is returned.

        Raises
        ------
        InvalidInputError
            A malformed item (shapes, region, source, non-finite values).
        """
        with self._db.session() as s:
            keys = [i.key for i in items if i.key is not None]
            existing: dict[str, int] = {}
            if keys:
                found = s.execute(
                    select(Trajectory.key, Trajectory.id).where(Trajectory.key.in_(keys))
                )
                existing = {str(k): int(i) for k, i in found}
            seq = _next_region_seq(s)
            ids: list[int] = []
            for item in items:
                if item.key is not None and item.key in existing:
                    ids.append(existing[item.key])
                    continue
                row = _encode_row(item, seq.get(item.region, 0))
                seq[item.region] = row.region_seq + 1
                s.add(row)
                s.flush()
                if item.key is not None:
                    existing[item.key] = row.id
                ids.append(row.id)
            return ids

    def get(self, trajectory_id: int) -> TrajectoryRecord:
        """One trajectory (NotFoundError otherwise)."""
        with self._db.session(write=False) as s:
            row = s.get(Trajectory, trajectory_id)
            if row is None:
                raise NotFoundError(f"trajectory {trajectory_id} not found")
            return trajectory_record(row)

    def list(
        self,
        *,
        region: int | None = None,
        source: TrajectorySource | str | None = None,
        job_id: int | None = None,
        limit: int | None = None,
        offset: int = 0,
    ) -> list[TrajectoryRecord]:
        """Trajectories by id, optionally filtered."""
        query = select(Trajectory).order_by(Trajectory.id).offset(offset)
        if region is not None:
            query = query.where(Trajectory.region == region)
        if source is not None:
            query = query.where(Trajectory.source == TrajectorySource(source).value)
        if job_id is not None:
            query = query.where(Trajectory.job_id == job_id)
        if limit is not None:
            query = query.limit(limit)
        with self._db.session(write=False) as s:
            return [trajectory_record(r) for r in s.scalars(query)]

    def count(self, *, region: int | None = None) -> int:
        """Number of stored trajectories (in ``region`` if given)."""
        query = select(func.count(Trajectory.id))
        if region is not None:
            query = query.where(Trajectory.region == region)
        with self._db.session(write=False) as s:
            return int(s.scalar(query) or 0)
