"""Engine, sessions and migrations: :func:`open_store` and the :class:`Store` facade.

Rules of the storage contract (every backend, every repository):

- ``with store.session() as s:`` owns one transaction: commit on success, rollback on any
  exception. Repository calls made inside it join that transaction, so several calls are
  atomic together; outside it, each repository call is its own transaction.
- Driver errors never escape: integrity violations become
  :class:`~mpctune.errors.ConflictError`, a lost or refused connection (or a lock timeout)
  :class:`TransientStoreError`, everything else :class:`StoreError`. A transient error
  rolled the whole transaction back, so an idempotent call may simply be made again
  (:func:`retry_transient`).
- PostgreSQL connections are pinged on checkout, so one the server dropped while it sat in
  the pool (restart, ``pg_terminate_backend``, a network cut) is replaced, not handed out.
- SQLite runs in WAL mode with a busy timeout, and write transactions start with
  ``BEGIN IMMEDIATE`` so that concurrent writers (API and worker processes) wait for the lock
  instead of failing on a read-to-write upgrade.
"""

from __future__ import annotations

import contextvars
import logging
import sqlite3
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal, TypeVar, cast

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.dialects.postgresql import insert as postgresql_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.engine import make_url
from sqlalchemy.exc import (
    DBAPIError,
    DisconnectionError,
    IntegrityError,
    InterfaceError,
    OperationalError,
    SQLAlchemyError,
)
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import StaticPool

from mpctune.errors import ConflictError, InvalidInputError, MpctuneError
from mpctune.settings import sqlite_file_folder

_log = logging.getLogger(__name__)
_MIGRATIONS = Path(__file__).with_name("migrations")
_WRITE_OPTION = "mpctune_write"
SQLITE_BUSY_TIMEOUT_MS = 30_000
# PostgreSQL connections older than this are replaced at checkout [s] (firewalls and
# poolers drop idle connections after some minutes).
POOL_RECYCLE_S = 300
T = TypeVar("T")


class StoreError(MpctuneError, RuntimeError):
    """The database failed (unreachable, locked too long, driver error)."""


class TransientStoreError(StoreError):
    """The database was unreachable or dropped the connection; the transaction rolled back.

    Trying the same idempotent call again, after a short wait, is expected to succeed.
    """


def is_transient(exc: BaseException) -> bool:
    """Whether ``exc`` (or an error it was raised from) is a transient database failure."""
    seen: BaseException | None = exc
    for _ in range(8):  # the cause chain is short; bound it anyway
        if seen is None:
            return False
        if isinstance(seen, TransientStoreError | OperationalError | InterfaceError):
            return True
        if isinstance(seen, DisconnectionError):
            return True
        if isinstance(seen, DBAPIError) and seen.connection_invalidated:
            return True
        seen = seen.__cause__
    return False


def retry_transient(
    call: Callable[[], T],
    *,
    attempts: int = 6,
    first_delay_s: float = 0.1,
    backoff: float = 2.0,
    max_delay_s: float = 3.0,
    sleep: Callable[[float], None] = time.sleep,
) -> T:
    """``call()``, made again after a transient database failure (exponential backoff).

    Only for calls that are idempotent by construction (a read, a conditional update, an
    insert under a unique key): a transient error may have struck after the commit.

    Parameters
    ----------
    call : callable
        The operation.
    attempts : int
        Total tries (the last failure is raised).
    first_delay_s, backoff, max_delay_s : float
        Wait before the second try [s], its growth factor per try, and its cap [s].
    sleep : callable
        Injectable for tests.
    """
    delay = first_delay_s
    for attempt in range(attempts):
        try:
            return call()
        except Exception as exc:
            if attempt == attempts - 1 or not is_transient(exc):
                raise
            _log.warning("transient database error (try %d/%d): %s", attempt + 1, attempts, exc)
            sleep(delay)
            delay = min(delay * backoff, max_delay_s)
    raise AssertionError("unreachable: the last attempt returns or raises")


def _normalise_url(url: str) -> str:
    if url.startswith("postgresql://"):
        return "postgresql+psycopg://" + url[len("postgresql://") :]
    if not url.startswith(("sqlite://", "postgresql+psycopg://")):
        raise InvalidInputError(f"database url must be sqlite:// or postgresql://, got {url!r}")
    return url


def _set_wal(cursor: Any) -> None:
    # Switching a new file to WAL needs a moment without other writers; the busy handler
    # does not cover it, so retry briefly (WAL is persistent: later connections no-op).
    for attempt in range(200):
        try:
            cursor.execute("PRAGMA journal_mode=WAL")
            return
        except sqlite3.OperationalError:
            if attempt == 199:
                raise
            time.sleep(0.05)


def _sqlite_engine(url: str) -> Engine:
    sqlite_file_folder(url)
    memory = make_url(url).database in (None, "", ":memory:")
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_MS / 1000},
        **({"poolclass": StaticPool} if memory else {}),
    )

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn: Any, _record: Any) -> None:
        # Hand transaction control to SQLAlchemy (pysqlite's own BEGIN handling breaks
        # SAVEPOINT and BEGIN IMMEDIATE).
        dbapi_conn.isolation_level = None
        cursor = dbapi_conn.cursor()
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        if not memory:
            _set_wal(cursor)
            cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn: Any) -> None:
        write = conn.get_execution_options().get(_WRITE_OPTION, False)
        conn.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")

    return engine


def create_store_engine(url: str, *, pool_size: int = 20) -> Engine:
    """A SQLAlchemy engine configured for the store.

    Parameters
    ----------
    url : str
        ``sqlite:///file``, ``sqlite://`` (memory) or ``postgresql[+psycopg]://…``.
    pool_size : int
        PostgreSQL connection pool size (overflow allows as many again).
    """
    url = _normalise_url(url)
    if url.startswith("sqlite"):
        return _sqlite_engine(url)
    # Pre-ping costs one local round trip per checkout (~0.1 ms) and saves handing out a
    # connection the server dropped while pooled, which would fail its request (503).
    return create_engine(
        url,
        pool_size=pool_size,
        max_overflow=pool_size,
        pool_pre_ping=True,
        pool_recycle=POOL_RECYCLE_S,
    )


def _alembic_config(engine: Engine) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(_MIGRATIONS))
    cfg.set_main_option("sqlalchemy.url", engine.url.render_as_string(hide_password=False))
    return cfg


def migrate(engine: Engine, revision: str = "head", *, downgrade: bool = False) -> None:
    """Upgrade (or downgrade) the schema to ``revision`` under a database-wide lock.

    Several processes may open the store at once: PostgreSQL serialises them with an
    advisory lock, SQLite with its write lock (``BEGIN IMMEDIATE``).
    """
    cfg = _alembic_config(engine)
    with engine.execution_options(**{_WRITE_OPTION: True}).begin() as conn:
        if engine.dialect.name == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(727017)"))
        cfg.attributes["connection"] = conn
        if downgrade:
            command.downgrade(cfg, revision)
        else:
            command.upgrade(cfg, revision)


def translate_error(exc: SQLAlchemyError) -> MpctuneError:
    """Map a SQLAlchemy/driver error to the project's errors."""
    if isinstance(exc, IntegrityError):
        return ConflictError(f"conflicts with stored data: {exc.orig}")
    if is_transient(exc):
        return TransientStoreError(f"database unavailable: {getattr(exc, 'orig', exc)}")
    if isinstance(exc, DBAPIError):
        return StoreError(f"database error: {exc.orig}")
    return StoreError(f"database error: {exc}")


def insert_once(s: Session, find: Callable[[], T | None], make: Callable[[], T]) -> tuple[T, bool]:
    """The row ``find()`` sees, or a new ``make()`` row inserted in a savepoint.

    Returns the row and whether it was inserted. A unique-key race with another
    transaction ends in that transaction's row (store-internal helper of idempotent adds).
    """
    existing = find()
    if existing is not None:
        return existing, False
    row = make()
    try:
        with s.begin_nested():
            s.add(row)
    except IntegrityError:
        again = find()
        if again is None:
            raise
        return again, False
    return row, True


@lru_cache(maxsize=32)
def _insert_ignoring_conflicts_statement(dialect: str, model: type[Any]) -> Any:
    insert = postgresql_insert if dialect == "postgresql" else sqlite_insert
    return insert(model).on_conflict_do_nothing().returning(model)


def insert_ignoring_conflicts(s: Session, model: type[T], values: dict[str, Any]) -> T | None:
    """``INSERT … ON CONFLICT DO NOTHING RETURNING``: the new ORM row, or None when a unique
    key already holds one (one round trip, no savepoint; SQLite ≥ 3.35 and PostgreSQL).

    Python-side column defaults are filled in here (the statement is built once per model
    and executed with ``values``). Foreign-key violations still raise
    :class:`sqlalchemy.exc.IntegrityError`.
    """
    table = model.__table__  # type: ignore[attr-defined]
    params = dict(values)
    for column in table.columns:
        default = column.default
        if column.key not in params and default is not None and default.is_callable:
            params[column.key] = default.arg(None)
    statement = _insert_ignoring_conflicts_statement(s.get_bind().dialect.name, cast(Any, model))
    row = s.scalars(statement, params).one_or_none()
    return cast(T | None, row)


def _rollback(session: Session) -> None:
    # On a connection the server dropped, the rollback fails too; the original error is
    # the one to report (the transaction is gone either way).
    try:
        session.rollback()
    except SQLAlchemyError as exc:
        _log.warning("rollback failed: %s", exc)


class Database:
    """Sessions over one engine, with nested calls joining the outer transaction."""

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        # PostgreSQL reads run in autocommit (no BEGIN/COMMIT round trips); each statement
        # sees committed data. SQLite reads keep a deferred transaction (a snapshot, free).
        read_bind = (
            engine.execution_options(isolation_level="AUTOCOMMIT")
            if engine.dialect.name == "postgresql"
            else engine
        )
        self._read = sessionmaker(bind=read_bind, expire_on_commit=False)
        self._write = sessionmaker(
            bind=engine.execution_options(**{_WRITE_OPTION: True}), expire_on_commit=False
        )
        self._current: contextvars.ContextVar[Session | None] = contextvars.ContextVar(
            f"mpctune_session_{id(self)}", default=None
        )
        self.lock = threading.Lock()
        self._write_lock = threading.Lock()

    @property
    def kind(self) -> Literal["sqlite", "postgresql"]:
        """``"sqlite"`` or ``"postgresql"``."""
        return "sqlite" if self.engine.dialect.name == "sqlite" else "postgresql"

    @contextmanager
    def session(self, *, write: bool = True) -> Iterator[Session]:
        """One transaction; joins the enclosing one when nested (see the module rules)."""
        outer = self._current.get()
        if outer is not None:
            yield outer
            return
        # SQLite has one writer at a time. Threads of this process queue on a lock (woken at
        # once) instead of on SQLite's busy handler, which sleeps up to 100 ms per retry;
        # the busy timeout still arbitrates between processes.
        serialise = write and self.kind == "sqlite"
        if serialise:
            self._write_lock.acquire()
        maker = self._write if write else self._read
        session = maker()
        token = self._current.set(session)
        try:
            yield session
            session.commit()
        except SQLAlchemyError as exc:
            _rollback(session)
            raise translate_error(exc) from exc
        except BaseException:
            _rollback(session)
            raise
        finally:
            self._current.reset(token)
            session.close()
            if serialise:
                self._write_lock.release()
