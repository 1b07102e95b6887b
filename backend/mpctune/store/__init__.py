"""Storage: SQLAlchemy models, repositories returning frozen records, Alembic migrations.

The only package that imports SQLAlchemy; ORM objects never leave it. Open a store with
:func:`open_store` (SQLite file, in-memory SQLite or PostgreSQL via psycopg 3).
"""

from mpctune.store.database import StoreError
from mpctune.store.records import (
    ALLOWED_TRANSITIONS,
    ComparisonRecord,
    ControllerSetRecord,
    CostModelRecord,
    JobRecord,
    JobStatus,
    LabelKind,
    LabelRecord,
    Outcome,
    RegionResultRecord,
    Role,
    TrainingSet,
    TrajectoryIn,
    TrajectoryRecord,
    TrajectorySource,
    UserRecord,
    ValidationRecord,
    WorkerRecord,
)
from mpctune.store.store import Store, open_store

__all__ = [
    "ALLOWED_TRANSITIONS",
    "ComparisonRecord",
    "ControllerSetRecord",
    "CostModelRecord",
    "JobRecord",
    "JobStatus",
    "LabelKind",
    "LabelRecord",
    "Outcome",
    "RegionResultRecord",
    "Role",
    "Store",
    "StoreError",
    "TrainingSet",
    "TrajectoryIn",
    "TrajectoryRecord",
    "TrajectorySource",
    "UserRecord",
    "ValidationRecord",
    "WorkerRecord",
    "open_store",
]
