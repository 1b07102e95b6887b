"""A local ``mpctune serve`` in a child process, on a workspace folder of its own."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType

import httpx

from mpctune.errors import MpctuneError


class ServiceStartError(MpctuneError, RuntimeError):
    """The local service did not come up (its log is quoted)."""


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class LocalService:
    """``mpctune serve`` with ``workers`` local workers on ``workspace/mpctune.db``.

    Use as a context manager; the server and its workers are stopped on exit and the log is
    kept in ``workspace/serve.log``.

    Parameters
    ----------
    workspace : Path
        Folder for the SQLite database, DBOS state and the log (created).
    workers : int
        Local worker processes.
    database_url : str or None
        Another database instead of the workspace's SQLite file.
    env : mapping or None
        Extra environment variables of the service (e.g. ``MPCTUNE_CACHE_DIR``).
    startup_timeout_s : float
        How long to wait for ``/api/v1/health`` [s].
    """

    def __init__(
        self,
        workspace: Path,
        *,
        workers: int = 2,
        database_url: str | None = None,
        env: Mapping[str, str] | None = None,
        startup_timeout_s: float = 120.0,
    ):
        self.workspace = workspace
        self.extra_env = dict(env or {})
        self.startup_timeout_s = startup_timeout_s
        self.workers = workers
        self.port = free_port()
        self.base_url = f"http://127.0.0.1:{self.port}"
        self.database_url = database_url or f"sqlite:///{workspace / 'mpctune.db'}"
        self._proc: subprocess.Popen[bytes] | None = None
        self.log = workspace / "serve.log"

    def __enter__(self) -> LocalService:
        self.workspace.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ)
        env["MPCTUNE_DATABASE_URL"] = self.database_url
        env["MPCTUNE_LOG_LEVEL"] = "warning"
        env.pop("MPCTUNE_DBOS_SYSTEM_DATABASE_URL", None)  # derived from the database URL
        env.update(self.extra_env)
        argv = [sys.executable, "-m", "mpctune.cli", "serve", "--port", str(self.port)]
        argv += ["--workers", str(self.workers)]
        with self.log.open("wb") as log:
            self._proc = subprocess.Popen(
                argv, cwd=self.workspace, env=env, stdout=log, stderr=subprocess.STDOUT
            )
        self._wait_healthy(timeout_s=self.startup_timeout_s)
        return self

    @property
    def pid(self) -> int:
        """Process id of the ``mpctune serve`` process."""
        if self._proc is None:
            raise ServiceStartError("the service is not running")
        return self._proc.pid

    def _wait_healthy(self, *, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._proc is not None and self._proc.poll() is not None:
                break
            try:
                if httpx.get(f"{self.base_url}/api/v1/health", timeout=2.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.3)
        tail = self.log.read_text(errors="replace")[-3000:]
        self.__exit__(None, None, None)
        raise ServiceStartError(f"mpctune serve did not become healthy:\n{tail}")

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._proc is None or self._proc.poll() is not None:
            return
        self._proc.terminate()
        try:
            self._proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
