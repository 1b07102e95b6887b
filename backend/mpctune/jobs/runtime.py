"""The worker process's handles: its store and its engine configuration.

DBOS calls workflow functions with their recorded arguments only, so the objects a worker
opened at start-up (the application store) are reached through this module. It is set once
by :func:`mpctune.jobs.worker.run_worker` before DBOS is launched.
"""

from __future__ import annotations

from mpctune.errors import MpctuneError
from mpctune.store import Store

_store: Store | None = None


class WorkerNotStartedError(MpctuneError, RuntimeError):
    """Job code ran in a process that is not a started worker."""


def set_worker_store(store: Store | None) -> None:
    """Install (or, with None, remove) the store job code of this process uses."""
    global _store
    _store = store


def worker_store() -> Store:
    """The store of this worker process (WorkerNotStartedError outside a worker)."""
    if _store is None:
        raise WorkerNotStartedError("job code needs a started worker (mpctune worker)")
    return _store
