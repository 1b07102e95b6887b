"""The worker process: opens the store, launches DBOS and executes queued jobs until stopped.

Any number of workers may share one database (one machine with SQLite, any number of
machines with PostgreSQL). Each needs an executor id unique among the live workers; a
worker restarted with the id of one that died (``kill -9``, a crash, a reboot) first
recovers the workflows that one left pending, so its jobs resume where their last finished
step left off.

A worker that does not come back is taken over automatically: every worker writes a
heartbeat (``store.workers``) every ``heartbeat_s`` seconds, and one that has been silent
for ``stale_s`` seconds is claimed by exactly one live worker, which hands its pending
workflows back to the queues (:func:`adopt`). ``--adopt`` does the same at once, for an id
known to be gone.
"""

from __future__ import annotations

import fcntl
import logging
import os
import signal
import socket
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from mpctune.jobs.engine import (
    JOB_QUEUE,
    JOB_WORKER_CONCURRENCY,
    QUEUE_POLLING_INTERVAL_S,
    TASK_QUEUE,
    TASK_WORKER_CONCURRENCY,
    EngineConfig,
    JobEngineError,
    prepare_system_database,
)
from mpctune.jobs.runtime import set_worker_store
from mpctune.store import Store
from mpctune.store.database import retry_transient

_log = logging.getLogger(__name__)
# Workers' nice increment: below the API process on a shared machine (see run_worker).
WORKER_NICENESS = 10


# Slot locks held by this process for its lifetime (the kernel drops them when it dies).
_slot_locks: list[int] = []
MAX_SLOTS = 1024


def _slot_lock_dir() -> Path:
    folder = Path(tempfile.gettempdir()) / f"mpctune-worker-slots-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    return folder


def claim_slot(preferred: int = 0, *, lock_dir: Path | None = None) -> int:
    """The lowest free worker slot on this host from ``preferred`` on, held until exit.

    Each slot is an exclusive ``flock`` on a file; the kernel releases it when the process
    dies (``kill -9`` included), so a restarted worker gets its slot (and executor id) back,
    while two workers alive at once never share one.
    """
    folder = lock_dir or _slot_lock_dir()
    host = socket.gethostname()
    for slot in range(preferred, preferred + MAX_SLOTS):
        fd = os.open(folder / f"{host}-w{slot}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        _slot_locks.append(fd)
        return slot
    raise JobEngineError(f"no free worker slot among {preferred}..{preferred + MAX_SLOTS - 1}")


def default_executor_id(slot: int = 0) -> str:
    """``<hostname>-w<n>``, ``n`` the first slot from ``slot`` on no live worker here holds.

    Unique among the live workers of a host (``mpctune worker`` started twice gets ``w0``
    and ``w1``), and stable across restarts: a worker restarted after a crash takes the
    slot the dead one held, and so recovers its pending workflows at once.
    """
    return f"{socket.gethostname()}-w{claim_slot(slot)}"


def _register_queues() -> None:
    from dbos import DBOS

    DBOS.register_queue(
        JOB_QUEUE,
        worker_concurrency=JOB_WORKER_CONCURRENCY,
        polling_interval_sec=QUEUE_POLLING_INTERVAL_S,
        on_conflict="always_update",
    )
    DBOS.register_queue(
        TASK_QUEUE,
        worker_concurrency=TASK_WORKER_CONCURRENCY,
        polling_interval_sec=QUEUE_POLLING_INTERVAL_S,
        on_conflict="always_update",
    )


def warm_up() -> None:
    """Load the numerical core and compile (or load cached) numba kernels before taking jobs.

    The first task of a cold worker would otherwise spend seconds importing torch and
    compiling the closed loop while holding its queue slot.
    """
    try:
        import mpctune.costmodel
        import mpctune.tuning.region  # noqa: F401
        from mpctune.mpc import Weights
        from mpctune.plant import default_regions
        from mpctune.sim import step_response

        step_response(default_regions().regions[0], Weights.default())
    except Exception:  # a broken core must not keep the worker down: jobs report it
        _log.exception("warm-up failed; jobs needing the numerical core will fail")


def launch_engine(store: Store, config: EngineConfig, *, log_level: str = "warning") -> None:
    """Launch DBOS in this process on ``store``, with the job workflows registered.

    Parameters
    ----------
    store : Store
        The application store the job code uses (``open_store`` migrated it).
    config : EngineConfig
        System database URL and this worker's executor id.
    log_level : str
        DBOS's log level.
    """
    from dbos import DBOS

    from mpctune.jobs import workflows  # noqa: F401  (registers the workflows)

    set_worker_store(store)
    prepare_system_database(config.system_url)
    warm_up()
    DBOS(config=config.dbos_config(log_level))  # type: ignore[arg-type]
    DBOS.listen_queues([JOB_QUEUE, TASK_QUEUE])
    DBOS.launch()
    _register_queues()
    _log.info("worker %s listening on %s and %s", config.executor_id, JOB_QUEUE, TASK_QUEUE)


def shutdown_engine() -> None:
    """Stop DBOS in this process (running steps are abandoned and recovered on restart)."""
    from dbos import DBOS

    DBOS.destroy(destroy_registry=False)
    set_worker_store(None)


#: Seconds an orphaned worker may take to stop cleanly before it exits at once.
ORPHAN_GRACE_S = 10.0


def _watch_parent(stop: threading.Event, interval_s: float = 1.0) -> None:
    """Set ``stop`` once this process's parent has died (it is then re-parented); exit at
    once if a clean stop takes longer than :data:`ORPHAN_GRACE_S` (a busy task would keep
    an orphan alive: its work is durable, so the next worker redoes the unfinished step,
    exactly as after a kill -9 of the worker)."""
    parent = os.getppid()

    def watch() -> None:
        while not stop.wait(interval_s):
            if os.getppid() != parent:
                _log.warning("parent process %d is gone: stopping", parent)
                stop.set()
                time.sleep(ORPHAN_GRACE_S)
                _log.warning("still running %.0f s after the parent died: exiting", ORPHAN_GRACE_S)
                os._exit(3)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def adopt(executor_ids: Sequence[str]) -> int:
    """Re-enqueue the pending workflows of dead workers that will not come back.

    A worker's pending jobs are normally recovered when it restarts with its executor id;
    this hands those of workers gone for good to the queues, where any worker takes them.
    Never adopt a live worker's id: its running tasks would run twice (their results still
    could not be stored twice). Returns how many workflows were re-enqueued.
    """
    from dbos import DBOS

    handles = DBOS.recover_workflows(list(executor_ids)) if executor_ids else []
    _log.info("adopted %d workflows of %s", len(handles), ", ".join(executor_ids))
    return len(handles)


def announce_ready(store: Store, executor_id: str) -> None:
    """Record that this worker has warmed up (the Jobs page shows it ready, no longer warming
    up); idempotent, so a connection dropped at that moment is simply tried again."""
    retry_transient(
        lambda: store.workers.mark_ready(
            executor_id, hostname=socket.gethostname(), pid=os.getpid()
        )
    )


class Heartbeat:
    """This worker's heartbeat, and the takeover of workers found dead, on a thread.

    Parameters
    ----------
    store : Store
        The application store (``store.workers``).
    executor_id : str
        This worker's executor id.
    heartbeat_s, stale_s : float
        Beat period, and the silence after which a worker counts as dead [s].
    """

    def __init__(
        self,
        store: Store,
        executor_id: str,
        *,
        heartbeat_s: float,
        stale_s: float,
        system_url: str | None = None,
    ):
        self.store = store
        self.executor_id = executor_id
        self.heartbeat_s = heartbeat_s
        self.stale_s = stale_s
        # With a system database, each beat also reconciles job rows with their workflows.
        self.system_url = system_url
        self.takeover = threading.Event()  # set once DBOS is launched
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="heartbeat")
        # Takeover and reconciliation talk to the job engine, which may be slow to answer
        # (a dropped pool, a busy system database); on a thread of their own they never
        # delay a beat, so a live worker is never taken for dead because of them.
        self._supervisor = threading.Thread(target=self._supervise, daemon=True, name="takeover")

    def beat(self) -> None:
        """Write this worker's heartbeat."""
        self.store.workers.beat(self.executor_id, hostname=socket.gethostname(), pid=os.getpid())

    def take_over(self) -> list[str]:
        """Claim workers silent for ``stale_s``, re-enqueue their pending work; their ids."""
        claimed: list[str] = self.store.workers.claim_stale(self.executor_id, stale_s=self.stale_s)
        for dead in claimed:
            _log.warning("worker %s silent for over %.0f s: taking over", dead, self.stale_s)
            adopt([dead])
            self.store.workers.remove(dead, claimed_by=self.executor_id)
        return claimed

    def reconcile(self) -> None:
        """Enqueue jobs left without a workflow, record those whose workflow has ended."""
        if self.system_url is None:
            return
        from mpctune.jobs.engine import job_queue_client
        from mpctune.jobs.reconcile import reconcile_jobs

        reconcile_jobs(self.store, job_queue_client(self.system_url))

    def start(self) -> None:
        """Beat once now, then on the threads."""
        self.beat()
        self._thread.start()
        self._supervisor.start()

    def _run(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            try:
                # A beat is one idempotent write: retried through a dropped connection.
                retry_transient(self.beat, attempts=4)
            except Exception:  # the database is down: try again next period
                _log.exception("heartbeat failed")

    def _supervise(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            if not self.takeover.is_set():
                continue
            try:
                self.take_over()
                self.reconcile()
            except Exception:  # a database or engine hiccup: try again next period
                _log.exception("takeover / reconciliation failed")

    def stop(self) -> None:
        """Stop beating (the row stays: a stopped worker's pending work is taken over too)."""
        self._stop.set()
        self._thread.join(timeout=10)
        self._supervisor.join(timeout=10)


def run_worker(
    database_url: str,
    config: EngineConfig,
    *,
    log_level: str = "warning",
    stop: threading.Event | None = None,
    adopt_executors: Sequence[str] = (),
    exit_with_parent: bool = False,
    heartbeat_s: float = 10.0,
    stale_s: float = 60.0,
    niceness: int = WORKER_NICENESS,
) -> None:
    """Run a worker until SIGTERM/SIGINT (or until ``stop`` is set).

    Parameters
    ----------
    database_url : str
        Application database URL.
    config : EngineConfig
        System database URL and executor id.
    log_level : str
        DBOS's log level.
    stop : threading.Event or None
        Set it to stop the worker; by default SIGTERM and SIGINT do.
    adopt_executors : sequence of str
        Executor ids of dead workers whose pending jobs to take over (see :func:`adopt`).
    exit_with_parent : bool
        Stop when the parent process dies (the local workers of ``mpctune serve``, so none
        is left behind when ``serve`` is killed).
    heartbeat_s, stale_s : float
        Heartbeat period, and the silence after which another worker is taken over [s].
    niceness : int
        Added to this process's nice value (0 leaves it): CPU-bound tasks yield to the API
        sharing the machine, so grading stays responsive while a tune runs.
    """
    stop = stop or threading.Event()
    if niceness:
        os.nice(niceness)

    def _on_signal(signum: int, _frame: FrameType | None) -> None:
        stop.set()

    if exit_with_parent:
        _watch_parent(stop)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_signal)
        signal.signal(signal.SIGINT, _on_signal)
    from mpctune.store import open_store

    store = open_store(database_url)
    from mpctune.store.faults import install_from_environment

    install_from_environment(store.database.engine)  # reliability tests only
    # Beat from now on, through the (possibly long) warm-up, so a slow cold start is not
    # taken for dead; take others over only once DBOS is launched.
    heartbeat = Heartbeat(
        store,
        config.executor_id,
        heartbeat_s=heartbeat_s,
        stale_s=stale_s,
        system_url=config.system_url,
    )
    heartbeat.start()
    try:
        launch_engine(store, config, log_level=log_level)
    except BaseException:
        heartbeat.stop()
        raise
    try:
        # Warm-up done: the Jobs page shows this worker as ready, no longer warming up.
        announce_ready(store, config.executor_id)
        heartbeat.takeover.set()
        adopt(adopt_executors)
        stop.wait()
    finally:
        heartbeat.stop()
        shutdown_engine()
