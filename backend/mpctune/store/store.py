"""The :class:`Store` facade: one database, its repositories, and :func:`open_store`."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal

from sqlalchemy import text
from sqlalchemy.orm import Session

from mpctune.store.app_values import AppValueRepository
from mpctune.store.audit import AuditRepository
from mpctune.store.database import Database, create_store_engine, migrate
from mpctune.store.jobs import JobRepository, RegionResultRepository
from mpctune.store.labels import ComparisonRepository, LabelRepository
from mpctune.store.results import ControllerSetRepository, CostModelRepository
from mpctune.store.trajectories import TrajectoryRepository
from mpctune.store.users import UserRepository
from mpctune.store.validations import ValidationRepository
from mpctune.store.workers import WorkerRepository


class Store:
    """Everything the service stores, behind typed repositories returning frozen records.

    Build it with :func:`open_store`. Repository calls are transactions of their own
    unless made inside ``with store.session():``, which makes them one atomic unit.
    """

    def __init__(self, db: Database) -> None:
        self._db = db
        self.users = UserRepository(db)
        self.trajectories = TrajectoryRepository(db)
        self.labels = LabelRepository(db)
        self.comparisons = ComparisonRepository(db)
        self.app_values = AppValueRepository(db)
        self.cost_models = CostModelRepository(db)
        self.jobs = JobRepository(db)
        self.region_results = RegionResultRepository(db)
        self.controller_sets = ControllerSetRepository(db)
        self.validations = ValidationRepository(db)
        self.workers = WorkerRepository(db)
        self.audit = AuditRepository(db)

    @property
    def url(self) -> str:
        """The database URL (password hidden)."""
        return self._db.engine.url.render_as_string(hide_password=True)

    @property
    def kind(self) -> Literal["sqlite", "postgresql"]:
        """``"sqlite"`` or ``"postgresql"``."""
        return self._db.kind

    @property
    def database(self) -> Database:
        """The engine and session factory (for store-internal services)."""
        return self._db

    @contextmanager
    def session(self) -> Iterator[Session]:
        """One transaction that the repository calls inside it join.

        Commits on success, rolls back on any exception; driver errors come out as
        :class:`~mpctune.errors.ConflictError` or :class:`~mpctune.store.StoreError`.
        The yielded session is for grouping calls; code outside the store should not
        query it directly.
        """
        with self._db.session() as s:
            yield s

    def ping(self) -> bool:
        """Whether the database answers a trivial query."""
        with self._db.session(write=False) as s:
            return s.execute(text("SELECT 1")).scalar() == 1

    def close(self) -> None:
        """Dispose the connection pool."""
        self._db.engine.dispose()


def open_store(url: str, *, migrate_schema: bool = True) -> Store:
    """Open (and by default migrate to the newest schema) the database at ``url``.

    Parameters
    ----------
    url : str
        ``sqlite:///path/file.db`` (folder created; WAL mode, busy timeout),
        ``sqlite://`` (in memory, one shared connection) or
        ``postgresql[+psycopg]://user@host:port/db``.
    migrate_schema : bool
        Apply the Alembic migrations (safe when several processes open at once).

    Examples
    --------
    >>> store = open_store("sqlite://")
    >>> user, token = store.users.create("ada", "engineer")
    >>> store.users.by_token(token) == user
    True
    """
    engine = create_store_engine(url)
    if migrate_schema:
        migrate(engine)
    return Store(Database(engine))
