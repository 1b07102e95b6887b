"""Fault injection for reliability tests: make a process's database connections "drop".

On PostgreSQL a test drops real connections (``pg_terminate_backend`` of the service's own
backends). SQLite has no server to cut connections from, so this is its equivalent: on
``SIGUSR1`` every connection the process holds fails its next statement with the error
the driver raises on a closed connection; SQLAlchemy takes that for a disconnect and
invalidates the pool, exactly as after a drop (the transaction rolls back, the caller
sees a transient database error, the next checkout reconnects).

Off unless the process is started with ``MPCTUNE_FAULT_INJECTION=1``; workers
(:func:`mpctune.jobs.worker.run_worker`) and the API (:func:`mpctune.api.app.create_app`,
``mpctune serve``) install it then. Nothing here runs in production
otherwise.
"""

from __future__ import annotations

import logging
import os
import signal
import sqlite3
import threading
from typing import Any

from sqlalchemy import Engine, event

_log = logging.getLogger(__name__)
ENV_VAR = "MPCTUNE_FAULT_INJECTION"
_EPOCH = "mpctune_fault_epoch"


class ConnectionDrops:
    """Makes every connection ``engine`` holds fail its next statement, as after a drop.

    Connections opened after a :meth:`drop` work, as reconnecting after a real drop does;
    each one opened before fails its next statement with the driver's closed-connection
    error, which SQLAlchemy treats as a disconnect (it invalidates the pool).

    Parameters
    ----------
    engine : Engine
        The engine whose connections to drop.
    """

    def __init__(self, engine: Engine) -> None:
        self.engine = engine
        self.drops = 0
        self.failed = 0
        # Re-entrant: the signal handler may interrupt a statement on the main thread.
        self._lock = threading.RLock()
        event.listen(engine, "connect", self._on_connect)
        event.listen(engine, "before_cursor_execute", self._before_execute)

    def drop(self) -> None:
        """Cut every connection open now (safe in a signal handler)."""
        with self._lock:
            self.drops += 1

    def _on_connect(self, _dbapi_connection: Any, record: Any) -> None:
        record.info[_EPOCH] = self.drops

    def _before_execute(self, conn: Any, *_args: Any) -> None:
        info = conn.info
        with self._lock:
            if info.get(_EPOCH, 0) >= self.drops:
                return
            info[_EPOCH] = self.drops  # it fails once, then counts as reconnected
            self.failed += 1
        # The message SQLAlchemy's SQLite dialect recognises as a disconnect.
        raise sqlite3.ProgrammingError("Cannot operate on a closed database.")

    def remove(self) -> None:
        """Stop injecting."""
        event.remove(self.engine, "connect", self._on_connect)
        event.remove(self.engine, "before_cursor_execute", self._before_execute)


def install_from_environment(engine: Engine) -> ConnectionDrops | None:
    """Arm :class:`ConnectionDrops` on ``SIGUSR1`` when ``MPCTUNE_FAULT_INJECTION=1``.

    Only from the main thread (signal handlers live there); returns None when not enabled.
    """
    value = os.environ.get(ENV_VAR, "").strip()
    if value in ("", "0") or threading.current_thread() is not threading.main_thread():
        return None
    drops = ConnectionDrops(engine)

    def on_signal(_signum: int, _frame: Any) -> None:
        drops.drop()

    signal.signal(signal.SIGUSR1, on_signal)
    _log.warning("fault injection armed: SIGUSR1 drops every open database connection")
    return drops
