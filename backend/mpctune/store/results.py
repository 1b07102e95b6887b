"""Trained cost models (versioned per name) and tuned controller sets."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, select

from mpctune.errors import InvalidInputError, NotFoundError
from mpctune.store.database import Database, insert_once
from mpctune.store.models import ControllerSet, CostModel
from mpctune.store.records import ControllerSetRecord, CostModelRecord, JSONDict


def _cost_model_record(row: CostModel) -> CostModelRecord:
    return CostModelRecord(
        id=row.id,
        name=row.name,
        version=row.version,
        feature_set=row.feature_set,
        metrics=row.metrics,
        provenance=row.provenance,
        n_labels=row.n_labels,
        created_at=row.created_at,
        artifact=bytes(row.artifact),
    )


class CostModelRepository:
    """Cost models: the artefact bytes with metrics and training provenance."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def add(
        self,
        name: str,
        artifact: bytes,
        metrics: JSONDict,
        feature_set: str,
        provenance: JSONDict,
        n_labels: int,
    ) -> CostModelRecord:
        """Store a new version of cost model ``name`` (versions count from 1).

        ``provenance`` may carry ``label_ids`` and ``splits`` (``"train"``/``"dev"``/
        ``"test"`` per label) so the API can show predicted against given grades per split.
        """
        if not name or len(name) > 64:
            raise InvalidInputError("name: must be 1 to 64 characters")
        with self._db.session() as s:
            latest = s.scalar(select(func.max(CostModel.version)).where(CostModel.name == name))
            row = CostModel(
                name=name,
                version=int(latest or 0) + 1,
                feature_set=feature_set,
                metrics=dict(metrics),
                provenance=dict(provenance),
                n_labels=int(n_labels),
                artifact=bytes(artifact),
            )
            s.add(row)
            s.flush()
            return _cost_model_record(row)

    def get(self, cost_model_id: int) -> CostModelRecord:
        """One cost model (NotFoundError otherwise)."""
        with self._db.session(write=False) as s:
            row = s.get(CostModel, cost_model_id)
            if row is None:
                raise NotFoundError(f"cost model {cost_model_id} not found")
            return _cost_model_record(row)

    def latest(self, name: str | None = None) -> CostModelRecord | None:
        """The newest cost model (of ``name`` if given), or None."""
        query = select(CostModel).order_by(CostModel.id.desc()).limit(1)
        if name is not None:
            query = query.where(CostModel.name == name)
        with self._db.session(write=False) as s:
            row = s.scalar(query)
            return None if row is None else _cost_model_record(row)

    def latest_id(self) -> int | None:
        """Id of the newest cost model, or None (one indexed lookup)."""
        with self._db.session(write=False) as s:
            value = s.scalar(select(func.max(CostModel.id)))
            return None if value is None else int(value)

    def list(self) -> list[CostModelRecord]:
        """All cost models, newest first."""
        with self._db.session(write=False) as s:
            rows = s.scalars(select(CostModel).order_by(CostModel.id.desc()))
            return [_cost_model_record(r) for r in rows]


def _controller_record(row: ControllerSet) -> ControllerSetRecord:
    return ControllerSetRecord(
        id=row.id,
        job_id=row.job_id,
        cost_model_id=row.cost_model_id,
        regions=list(row.regions),
        provenance=row.provenance,
        responses=row.responses,
        validation=row.validation,
        created_at=row.created_at,
    )


def _check_regions(regions: Sequence[JSONDict]) -> list[JSONDict]:
    required = ("region", "theta", "P", "Q", "R")
    for i, entry in enumerate(regions):
        missing = [k for k in required if k not in entry]
        if missing:
            raise InvalidInputError(f"regions[{i}]: missing {missing}")
    return [dict(r) for r in regions]


class ControllerSetRepository:
    """Tuned controller sets (format in :class:`~mpctune.store.records.ControllerSetRecord`)."""

    def __init__(self, db: Database) -> None:
        self._db = db

    def add(
        self,
        *,
        regions: Sequence[JSONDict],
        provenance: JSONDict,
        job_id: int | None = None,
        cost_model_id: int | None = None,
        responses: JSONDict | None = None,
    ) -> ControllerSetRecord:
        """Store a controller set; one per job (adding again for a job returns the first)."""
        entries = _check_regions(regions)
        with self._db.session() as s:

            def find() -> ControllerSet | None:
                if job_id is None:
                    return None
                return s.scalar(select(ControllerSet).where(ControllerSet.job_id == job_id))

            def make() -> ControllerSet:
                return ControllerSet(
                    job_id=job_id,
                    cost_model_id=cost_model_id,
                    regions=entries,
                    provenance=dict(provenance),
                    responses=responses,
                )

            existing, _ = insert_once(s, find, make)
            s.flush()
            return _controller_record(existing)

    def get(self, controller_set_id: int) -> ControllerSetRecord:
        """One controller set (NotFoundError otherwise)."""
        with self._db.session(write=False) as s:
            row = s.get(ControllerSet, controller_set_id)
            if row is None:
                raise NotFoundError(f"controller set {controller_set_id} not found")
            return _controller_record(row)

    def list(self) -> list[ControllerSetRecord]:
        """All controller sets, newest first."""
        with self._db.session(write=False) as s:
            rows = s.scalars(select(ControllerSet).order_by(ControllerSet.id.desc()))
            return [_controller_record(r) for r in rows]

    def previous(self, controller_set_id: int) -> ControllerSetRecord | None:
        """The newest set stored before ``controller_set_id`` (lower id), or None."""
        query = (
            select(ControllerSet)
            .where(ControllerSet.id < controller_set_id)
            .order_by(ControllerSet.id.desc())
            .limit(1)
        )
        with self._db.session(write=False) as s:
            row = s.scalar(query)
            return None if row is None else _controller_record(row)

    def set_validation(self, controller_set_id: int, validation: JSONDict) -> ControllerSetRecord:
        """Attach (or replace) the legacy single-slot validation of a controller set.

        Kept for old rows and callers; the ``validate`` job stores every validation in
        :class:`~mpctune.store.validations.ValidationRepository` instead.
        """
        with self._db.session() as s:
            row = s.get(ControllerSet, controller_set_id, with_for_update=True)
            if row is None:
                raise NotFoundError(f"controller set {controller_set_id} not found")
            row.validation = dict(validation)
            s.flush()
            return _controller_record(row)

    def set_responses(
        self, controller_set_id: int, responses: dict[str, Any]
    ) -> ControllerSetRecord:
        """Attach (or replace) the per-region step responses of a controller set."""
        with self._db.session() as s:
            row = s.get(ControllerSet, controller_set_id, with_for_update=True)
            if row is None:
                raise NotFoundError(f"controller set {controller_set_id} not found")
            row.responses = dict(responses)
            s.flush()
            return _controller_record(row)
