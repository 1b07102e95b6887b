"""SQLAlchemy 2 typed ORM models (internal to :mod:`mpctune.store`).

The Alembic migrations under ``migrations/versions`` create exactly this schema; a test
compares the two.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    text,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

NAMING = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def utcnow() -> datetime:
    """The current time, timezone-aware UTC."""
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """A timestamp stored as UTC and always read back timezone-aware (SQLite drops tz)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class Base(DeclarativeBase):
    """Declarative base with the project's constraint naming convention."""

    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        datetime: UTCDateTime(),
        dict[str, Any]: JSON(),
    }


class User(Base):
    __tablename__ = "users"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    disabled: Mapped[bool] = mapped_column(Boolean, default=False, server_default=text("false"))


class Trajectory(Base):
    __tablename__ = "trajectories"
    __table_args__ = (
        Index("ix_trajectories_cold_order", "n_labels", "region_seq", "region", "id"),
        Index("ix_trajectories_region_order", "region", "n_labels", "region_seq", "id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    region: Mapped[int] = mapped_column(Integer)
    source: Mapped[str] = mapped_column(String(16))
    weights: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    n_samples: Mapped[int] = mapped_column(Integer)
    t: Mapped[bytes] = mapped_column(LargeBinary)
    y_norm: Mapped[bytes] = mapped_column(LargeBinary)
    y_phys: Mapped[bytes] = mapped_column(LargeBinary)
    u: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True)
    reference: Mapped[bytes] = mapped_column(LargeBinary)
    y0: Mapped[bytes] = mapped_column(LargeBinary)
    feature_set: Mapped[str] = mapped_column(String(64))
    feature_version: Mapped[int] = mapped_column(Integer)
    features: Mapped[bytes] = mapped_column(LargeBinary)
    key: Mapped[str | None] = mapped_column(String(128), unique=True, nullable=True)
    job_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    n_labels: Mapped[int] = mapped_column(Integer, default=0, server_default=text("0"))
    region_seq: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Label(Base):
    __tablename__ = "labels"
    __table_args__ = (
        UniqueConstraint("user_id", "client_key"),
        Index(
            "uq_labels_synthetic_client_key",
            "client_key",
            unique=True,
            sqlite_where=text("user_id IS NULL"),
            postgresql_where=text("user_id IS NULL"),
        ),
        Index("ix_labels_user_id_trajectory_id", "user_id", "trajectory_id"),
        Index("ix_labels_trajectory_id", "trajectory_id"),
        # One live first grade per person and response; a repeated probe is the only
        # second one (0006).
        Index(
            "uq_labels_user_id_trajectory_id_first",
            "user_id",
            "trajectory_id",
            unique=True,
            sqlite_where=text("deleted_at IS NULL AND NOT probe"),
            postgresql_where=text("deleted_at IS NULL AND NOT probe"),
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    trajectory_id: Mapped[int] = mapped_column(ForeignKey("trajectories.id", ondelete="CASCADE"))
    user_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="CASCADE"), nullable=True
    )
    grade: Mapped[float] = mapped_column(Float)
    kind: Mapped[str] = mapped_column(String(16))
    client_key: Mapped[str] = mapped_column(String(64))
    time_taken_ms: Mapped[int | None] = mapped_column(Integer, nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    # Soft delete (undo): the row stays for models' provenance and the audit trail; the
    # author is a plain id (users are disabled, never deleted; see migration 0004).
    deleted_at: Mapped[datetime | None] = mapped_column(nullable=True)
    deleted_by: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # A repeated-probe grade: the person's second grade of this response, asked for (0006).
    probe: Mapped[bool] = mapped_column(Boolean, default=False, server_default=text("false"))


class Lease(Base):
    """A response handed to one person (``/labelling/next``) and kept from their other
    sessions until ``expires_at``; a probe lease also allows their second grade of it."""

    __tablename__ = "leases"

    user_id: Mapped[int] = mapped_column(
        ForeignKey("users.id", ondelete="CASCADE"), primary_key=True
    )
    trajectory_id: Mapped[int] = mapped_column(
        ForeignKey("trajectories.id", ondelete="CASCADE"), primary_key=True
    )
    probe: Mapped[bool] = mapped_column(Boolean)
    expires_at: Mapped[datetime] = mapped_column()
    # The client session holding it ('' for none): it may be handed the response again (0007).
    holder: Mapped[str] = mapped_column(String(64), default="", server_default=text("''"))


class Skip(Base):
    __tablename__ = "skips"
    __table_args__ = (UniqueConstraint("user_id", "trajectory_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    trajectory_id: Mapped[int] = mapped_column(ForeignKey("trajectories.id", ondelete="CASCADE"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Comparison(Base):
    __tablename__ = "comparisons"
    __table_args__ = (
        UniqueConstraint("user_id", "client_key"),
        Index("ix_comparisons_user_id_a_id_b_id", "user_id", "a_id", "b_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    a_id: Mapped[int] = mapped_column(ForeignKey("trajectories.id", ondelete="CASCADE"))
    b_id: Mapped[int] = mapped_column(ForeignKey("trajectories.id", ondelete="CASCADE"))
    user_id: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="CASCADE"), nullable=True
    )
    outcome: Mapped[str] = mapped_column(String(8))
    client_key: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    # Per-output verdicts beside the overall outcome: {"boost": "a", "egr": "tie"} (0005).
    verdicts: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


class AppValue(Base):
    """A named JSON value edited at run time (the grading rubric), see migration 0005."""

    __tablename__ = "app_values"

    key: Mapped[str] = mapped_column(String(64), primary_key=True)
    value: Mapped[dict[str, Any]] = mapped_column(JSON)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_by: Mapped[int | None] = mapped_column(Integer, nullable=True)


class CostModel(Base):
    __tablename__ = "cost_models"
    __table_args__ = (UniqueConstraint("name", "version"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer)
    feature_set: Mapped[str] = mapped_column(String(64))
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON)
    provenance: Mapped[dict[str, Any]] = mapped_column(JSON)
    n_labels: Mapped[int] = mapped_column(Integer)
    artifact: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class QueryRanking(Base):
    """One active-learning ranking of the pool, for one cost model and pool size."""

    __tablename__ = "query_rankings"
    __table_args__ = (UniqueConstraint("cost_model_id", "max_trajectory_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    cost_model_id: Mapped[int] = mapped_column(ForeignKey("cost_models.id", ondelete="CASCADE"))
    max_trajectory_id: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class QueryRank(Base):
    __tablename__ = "query_ranks"
    __table_args__ = (Index("ix_query_ranks_ranking_id_rank", "ranking_id", "rank"),)

    ranking_id: Mapped[int] = mapped_column(
        ForeignKey("query_rankings.id", ondelete="CASCADE"), primary_key=True
    )
    trajectory_id: Mapped[int] = mapped_column(
        ForeignKey("trajectories.id", ondelete="CASCADE"), primary_key=True
    )
    rank: Mapped[int] = mapped_column(Integer)


class Job(Base):
    __tablename__ = "jobs"
    __table_args__ = (
        Index("ix_jobs_status", "status"),
        Index("ix_jobs_kind", "kind"),
        Index("uq_jobs_submitted_by_client_key", "submitted_by", "client_key", unique=True),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(32))
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16))
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    message: Mapped[str] = mapped_column(Text, default="")
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    workflow_id: Mapped[str | None] = mapped_column(String(128), nullable=True)
    cancel_requested: Mapped[bool] = mapped_column(
        Boolean, default=False, server_default=text("false")
    )
    submitted_by: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), nullable=True
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(nullable=True)
    # Idempotent submission: one job per (submitter, client key).
    client_key: Mapped[str | None] = mapped_column(String(64), nullable=True)
    cancelled_by: Mapped[int | None] = mapped_column(Integer, nullable=True)


class AuditEvent(Base):
    """Who did what to which object, when (append-only)."""

    __tablename__ = "audit_events"
    __table_args__ = (Index("ix_audit_events_object", "object_kind", "object_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow)
    actor_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    action: Mapped[str] = mapped_column(String(32))
    object_kind: Mapped[str] = mapped_column(String(32))
    object_id: Mapped[int] = mapped_column(Integer)
    detail: Mapped[dict[str, Any]] = mapped_column(JSON)


class RegionResult(Base):
    __tablename__ = "region_results"
    __table_args__ = (UniqueConstraint("job_id", "region", "restart"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"))
    region: Mapped[int] = mapped_column(Integer)
    restart: Mapped[int] = mapped_column(Integer)
    payload: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class ControllerSet(Base):
    __tablename__ = "controller_sets"

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="SET NULL"), nullable=True, unique=True
    )
    cost_model_id: Mapped[int | None] = mapped_column(
        ForeignKey("cost_models.id", ondelete="SET NULL"), nullable=True
    )
    regions: Mapped[list[Any]] = mapped_column(JSON)
    provenance: Mapped[dict[str, Any]] = mapped_column(JSON)
    responses: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    validation: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Validation(Base):
    """One validation of a controller set (every one is kept; see store.validations)."""

    __tablename__ = "validations"
    __table_args__ = (Index("ix_validations_controller_set_id", "controller_set_id", "id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    controller_set_id: Mapped[int] = mapped_column(
        ForeignKey("controller_sets.id", ondelete="CASCADE")
    )
    job_id: Mapped[int | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="SET NULL"), nullable=True, unique=True
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    plants: Mapped[list[Any]] = mapped_column(JSON)
    summary: Mapped[dict[str, Any]] = mapped_column(JSON)
    series: Mapped[dict[str, Any] | None] = mapped_column(JSON, nullable=True)


class Worker(Base):
    """A job worker's heartbeat: live while ``last_seen`` is recent (see store.workers)."""

    __tablename__ = "workers"

    executor_id: Mapped[str] = mapped_column(String(128), primary_key=True)
    hostname: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_seen: Mapped[datetime] = mapped_column(default=utcnow)
    claimed_by: Mapped[str | None] = mapped_column(String(128), nullable=True)
    # Set once the worker has warmed up (kernels compiled, engine launched); NULL before (0005).
    ready_at: Mapped[datetime | None] = mapped_column(nullable=True)


class BenchRun(Base):
    """A bench's uploaded result of one run request of a refinement session (0008).

    One per (session, run): a second upload of the same content (same ``sha256``) finds
    this row, a different one is refused.  The response itself is a trajectory of source
    ``bench``.
    """

    __tablename__ = "bench_runs"
    __table_args__ = (UniqueConstraint("session_id", "run_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"))
    run_id: Mapped[int] = mapped_column(Integer)
    trajectory_id: Mapped[int] = mapped_column(
        ForeignKey("trajectories.id", ondelete="CASCADE"), unique=True
    )
    sha256: Mapped[str] = mapped_column(String(64))
    bench: Mapped[str | None] = mapped_column(String(64), nullable=True)
    uploaded_by: Mapped[int | None] = mapped_column(Integer, nullable=True)
    meta: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
