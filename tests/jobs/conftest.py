"""Fixtures of the job tests: a fresh database per test on SQLite and PostgreSQL, workers.

PostgreSQL: a database with a random name is created through the server's ``test``
database (env ``MPCTUNE_TEST_POSTGRES_URL``) for every test that asks for one and dropped
afterwards, so developers running the suite at the same time never share state. The DBOS
system tables live in the same database (schema ``dbos``); on SQLite in a sibling file.
"""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NoReturn

import psycopg
import pytest

from mpctune.jobs.engine import close_job_queue_clients, system_database_url
from mpctune.store import JobRecord, Store, open_store

PG_URL = os.environ.get(
    "MPCTUNE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)


def _libpq(url: str) -> str:
    return url.replace("postgresql+psycopg://", "postgresql://", 1)


def _with_database(url: str, name: str) -> str:
    head, _, _ = url.rpartition("/")
    return f"{head}/{name}"


def _postgres_up() -> bool:
    try:
        with psycopg.connect(_libpq(PG_URL), connect_timeout=3):
            return True
    except psycopg.Error:
        return False


@pytest.fixture(scope="session")
def postgres_available() -> bool:
    """Whether the PostgreSQL test server answers."""
    return _postgres_up()


@pytest.fixture
def postgres_url(
    postgres_available: bool, require_service: Callable[[str], NoReturn]
) -> Iterator[str]:
    """URL of a fresh, empty PostgreSQL database, dropped after the test (skipped without a
    server; under ``CI=true`` that fails: tests/conftest.py's ``require_service``)."""
    if not postgres_available:
        require_service(f"PostgreSQL is not reachable at {PG_URL}")
    name = f"mpctune_jobs_{secrets.token_hex(6)}"
    with psycopg.connect(_libpq(PG_URL), autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    try:
        yield _with_database(PG_URL, name)
    finally:
        close_job_queue_clients()
        with psycopg.connect(_libpq(PG_URL), autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A fresh application database URL on each backend."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'app.db'}"
        close_job_queue_clients()
    else:
        yield request.getfixturevalue("postgres_url")


@pytest.fixture
def store(database_url: str) -> Iterator[Store]:
    """A migrated store on ``database_url``."""
    s = open_store(database_url)
    yield s
    s.close()


@pytest.fixture
def system_url(database_url: str) -> str:
    """The DBOS system database that belongs to ``database_url``."""
    return system_database_url(database_url)


class Workers:
    """Worker processes (``python -m mpctune.jobs``) on one database, for a test.

    Each is started with ``start(executor_id)``; ``kill(executor_id)`` sends SIGKILL.
    Everything still alive is killed at teardown.
    """

    def __init__(self, database_url: str, log_dir: Path) -> None:
        self.database_url = database_url
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._runs = 0

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["MPCTUNE_DATABASE_URL"] = self.database_url
        env.pop("MPCTUNE_DBOS_SYSTEM_DATABASE_URL", None)
        return env

    def start(
        self, executor_id: str, *extra: str, env: dict[str, str] | None = None
    ) -> subprocess.Popen[bytes]:
        self._runs += 1
        log = (self.log_dir / f"worker-{executor_id}-{self._runs}.log").open("wb")
        proc = subprocess.Popen(
            [sys.executable, "-m", "mpctune.jobs", "--executor-id", executor_id, *extra],
            env={**self.env(), **(env or {})},
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        self.procs[executor_id] = proc
        return proc

    def kill(self, executor_id: str) -> None:
        proc = self.procs.pop(executor_id)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)

    def logs(self) -> str:
        return "\n".join(p.read_text(errors="replace") for p in sorted(self.log_dir.glob("*.log")))

    def stop_all(self) -> None:
        # SIGKILL: nothing is left to finish, and a graceful DBOS shutdown costs seconds.
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
        for proc in self.procs.values():
            proc.wait(timeout=30)
        self.procs.clear()


@pytest.fixture
def workers(database_url: str, tmp_path: Path) -> Iterator[Workers]:
    """Start/kill worker processes on the test's database; all stopped at teardown."""
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    w = Workers(database_url, log_dir)
    try:
        yield w
    finally:
        w.stop_all()


def wait_for(
    store: Store,
    job_id: int,
    done: Callable[[JobRecord], bool],
    *,
    timeout_s: float,
    describe: Callable[[], str] = lambda: "",
) -> JobRecord:
    """Poll the job until ``done(job)``; fail the test with its state after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    job = store.jobs.get(job_id)
    while not done(job):
        if time.monotonic() > deadline:
            pytest.fail(f"job {job_id} stuck: {job}\n{describe()}")
        time.sleep(0.2)
        job = store.jobs.get(job_id)
    return job


def is_finished(job: JobRecord) -> bool:
    """Whether the job reached a terminal state."""
    return job.status.is_terminal


@pytest.fixture(scope="session")
def cost_model_artifact() -> tuple[bytes, dict[str, object]]:
    """A small cost model trained once per session: its bytes and metrics."""
    return train_small_cost_model()


@pytest.fixture
def cost_model_id(store: Store, cost_model_artifact: tuple[bytes, dict[str, object]]) -> int:
    """The session's small cost model, stored in this test's store."""
    artifact, metrics = cost_model_artifact
    record = store.cost_models.add(
        "test-model", artifact, metrics=metrics, feature_set="extended",
        provenance={"source": "tests/jobs"}, n_labels=40,
    )  # fmt: skip
    return record.id


def train_small_cost_model(*, seed: int = 0, n: int = 40) -> tuple[bytes, dict[str, object]]:
    """Train a small cost model on graded closed-loop responses: (artifact bytes, metrics).

    The grades come from a fixed, monotone badness of the features (larger features → lower
    grade), so the model is a real one of the EXTENDED feature set.
    """
    import numpy as np

    from mpctune.costmodel import LabelSet, TrainConfig, train_cost_model
    from mpctune.features import EXTENDED, response_features
    from mpctune.mpc import random_weights
    from mpctune.plant import default_regions
    from mpctune.sim import step_response

    rng = np.random.default_rng(seed)
    regions = default_regions().regions
    F = np.vstack(
        [
            response_features(
                step_response(regions[i % len(regions)], random_weights(rng)), EXTENDED
            ).values
            for i in range(n)
        ]
    )
    scale = np.maximum(np.abs(F).mean(axis=0), 1e-9)
    grades = np.clip(10.0 - 2.0 * (np.abs(F) / scale).mean(axis=1), 0.0, 10.0)
    labels = LabelSet(F, grades, feature_set=EXTENDED)
    config = TrainConfig(ensemble=1, max_epochs=150, patience=30)
    model = train_cost_model(labels, config=config, seed=seed)
    return model.to_bytes(), {k: m.to_dict() for k, m in model.metrics.items()}
