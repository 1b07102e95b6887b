"""``mpctune serve`` and ``mpctune worker``: the HTTP service and the job workers.

``serve`` applies the migrations, starts ``--workers N`` local worker processes (default
``Settings.workers``; none with ``--no-worker``), restarts any that dies (with the same
executor id, so it recovers that worker's pending jobs), and serves the API and frontend
with uvicorn. ``worker`` runs one worker in the foreground; start as many as there are
cores, on any machines that share the database.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from typing import Annotated, Any

import typer

_SUPERVISE_INTERVAL_S = 1.0
_STOP_TIMEOUT_S = 10.0
_STABLE_AFTER_S = 60.0
_MAX_BACKOFF_S = 60.0
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class LocalWorkers:
    """Worker subprocesses of ``mpctune serve``, restarted when one exits unexpectedly.

    Parameters
    ----------
    count : int
        Number of worker processes (slots 0..count-1; executor ids ``<host>-w<slot>``).
    log_level : str
        Log level passed to each worker.
    """

    def __init__(self, count: int, log_level: str) -> None:
        self.count = count
        self.log_level = log_level
        self._procs: dict[int, subprocess.Popen[bytes]] = {}
        self._started: dict[int, float] = {}
        self._delay: dict[int, float] = {}
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._supervise, daemon=True, name="workers")

    def _spawn(self, slot: int) -> None:
        from mpctune.jobs.__main__ import worker_command

        argv = [
            *worker_command(),
            *("--slot", str(slot), "--log-level", self.log_level, "--exit-with-parent"),
        ]
        self._procs[slot] = subprocess.Popen(argv, env=dict(os.environ))
        self._started[slot] = time.monotonic()

    def start(self) -> None:
        """Start every worker and the supervising thread."""
        for slot in range(self.count):
            self._spawn(slot)
        self._thread.start()

    def _restart_due(self, slot: int) -> bool:
        """Whether a dead worker may be respawned now (backs off while it keeps crashing)."""
        now = time.monotonic()
        if now - self._started[slot] > _STABLE_AFTER_S:
            self._delay[slot] = 0.0  # it had run a while: restart at once
        wait = self._delay.get(slot, 0.0)
        if now - self._started[slot] < wait:
            return False
        self._delay[slot] = min(_MAX_BACKOFF_S, max(_SUPERVISE_INTERVAL_S, 2.0 * wait))
        return True

    def _supervise(self) -> None:
        while not self._stopping.wait(_SUPERVISE_INTERVAL_S):
            for slot, proc in list(self._procs.items()):
                if proc.poll() is None or self._stopping.is_set() or not self._restart_due(slot):
                    continue
                typer.echo(f"worker {slot} exited ({proc.returncode}); restarting", err=True)
                self._spawn(slot)

    def stop(self) -> None:
        """SIGTERM every worker, then SIGKILL those still alive after a grace period."""
        self._stopping.set()
        for proc in self._procs.values():
            if proc.poll() is None:
                proc.terminate()
        deadline = time.monotonic() + _STOP_TIMEOUT_S
        for proc in self._procs.values():
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def browser_address(host: str, port: int) -> str:
    """The address to open in a browser for a server bound to ``host``:``port``.

    Examples
    --------
    >>> browser_address("0.0.0.0", 8000)
    'http://localhost:8000/'
    >>> browser_address("::1", 8080)
    'http://[::1]:8080/'
    """
    if host in ("0.0.0.0", "::", ""):  # every interface: this machine's own name works
        host = "localhost"
    return f"http://[{host}]:{port}/" if ":" in host else f"http://{host}:{port}/"


def _run_server(config: Any, announce: str | None = None) -> None:
    """Run uvicorn with ``config`` until SIGTERM/SIGINT, then return (without re-raising).

    uvicorn re-raises the signal it caught once it has stopped, which would end this
    process before it stops its local workers; here the signal only stops the server.
    ``announce`` is printed once the server listens (whatever the log level).
    """
    import uvicorn

    class _Server(uvicorn.Server):
        async def startup(self, sockets: Any = None) -> None:
            await super().startup(sockets=sockets)
            if announce and self.started:
                typer.echo(announce)

        @contextlib.contextmanager
        def capture_signals(self) -> Iterator[None]:
            if threading.current_thread() is not threading.main_thread():
                yield
                return
            previous = {sig: signal.signal(sig, self.handle_exit) for sig in _STOP_SIGNALS}
            try:
                yield
            finally:
                for sig, handler in previous.items():
                    signal.signal(sig, handler)

    _Server(config).run()


def _seed_demo() -> None:
    from mpctune.jobs.demo import seed_demo
    from mpctune.settings import get_settings
    from mpctune.store import open_store

    for line in seed_demo(open_store(get_settings().database_url)):
        typer.echo(line)


def serve(
    host: Annotated[str | None, typer.Option(help="Bind address (default: settings).")] = None,
    port: Annotated[int | None, typer.Option(help="TCP port (default: settings).")] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="Local worker processes (default: settings).")
    ] = None,
    no_worker: Annotated[
        bool, typer.Option("--no-worker", help="Serve the API only; workers run elsewhere.")
    ] = False,
    seed_demo: Annotated[
        bool, typer.Option("--seed-demo", help="Create demo users and a first generate job.")
    ] = False,
) -> None:
    """Serve the REST API and the browser app, with local job workers."""
    import uvicorn

    from mpctune.api import create_app
    from mpctune.settings import get_settings
    from mpctune.store import open_store

    settings = get_settings()
    settings.export_environment()
    store = open_store(settings.database_url)
    from mpctune.store.faults import install_from_environment

    install_from_environment(store.database.engine)  # reliability tests only
    if seed_demo:
        _seed_demo()
    count = 0 if no_worker else (settings.workers if workers is None else workers)
    config = uvicorn.Config(
        create_app(store=store, settings=settings),
        host=host or settings.host,
        port=port or settings.port,
        log_level=settings.log_level,
    )
    local = LocalWorkers(count, settings.log_level)
    local.start()
    address = browser_address(config.host, config.port)
    try:
        _run_server(config, announce=f"mpctune is serving: open {address} in a browser")
    finally:
        local.stop()


def worker(
    slot: Annotated[int, typer.Option(help="Worker slot on this host (executor id).")] = 0,
    executor_id: Annotated[
        str | None,
        typer.Option(help="Executor id (default <hostname>-w<n>, n the first free slot here)."),
    ] = None,
    log_level: Annotated[str, typer.Option(help="Log level.")] = "warning",
    adopt: Annotated[
        list[str] | None,
        typer.Option(help="Executor id of a dead worker whose pending jobs to take over."),
    ] = None,
) -> None:
    """Run one job worker in the foreground until SIGTERM or Ctrl-C."""
    from mpctune.jobs.__main__ import run_from_settings

    run_from_settings(
        slot=slot, executor_id=executor_id, log_level=log_level, adopt=tuple(adopt or ())
    )


def register(app: typer.Typer) -> None:
    """Add ``serve`` and ``worker`` to the ``mpctune`` app."""
    app.command("serve")(serve)
    app.command("worker")(worker)
