"""Reliability under bad luck: grading and jobs through dropped database connections, and
grading latency while a full tune runs.

One ``mpctune serve`` with two local workers on a fresh database (PostgreSQL by default,
``MPCTUNE_BENCH_DB=sqlite`` for a SQLite file), seeded with calibrators and a pool of step
responses. Three phases, one load generator (``GRADERS`` asyncio calibrators, each doing
``ROUNDS`` of ``GET /labelling/next`` + ``POST /labels`` with a think time, on the pool
of :mod:`grading_load`):

1. *idle*: grading alone → ``grading_p95_idle_ms``; then a cost model is trained on the
   grades (a ``train`` job);
2. *busy*: a full tune (12 regions, the default budget) runs on both workers while the same
   load grades → ``grading_p95_busy_ms``; the tune is cancelled afterwards;
3. *chaos*: grading again while a ``generate``, a ``train`` and a small ``tune`` job run,
   and every ``DROP_EVERY_S`` the database connections of the service are dropped
   (PostgreSQL: ``pg_terminate_backend`` of every backend of the database but the
   dropper's; SQLite: ``SIGUSR1`` to the server and its workers, started with
   ``MPCTUNE_FAULT_INJECTION=1``, see :mod:`mpctune.store.faults`).

Clients retry a failed request (5xx or connection error) with the same client key, as the
browser app does, and remember every grade the server accepted. Afterwards the database is
checked: every accepted grade stored exactly once (``labels_lost``, ``duplicates``), every
chaos job ``succeeded`` (``jobs_ok``), none left queued or running (``stuck_jobs``).

Last line:
``reliability drops=<n> jobs_ok=<k>/<m> labels_lost=0 duplicates=0 stuck_jobs=0
grading_p95_busy_ms=<t> grading_p95_idle_ms=<t0>``

Environment: ``MPCTUNE_TEST_POSTGRES_URL`` (maintenance database through which a randomly
named one is created and dropped), ``MPCTUNE_BENCH_DB``, ``MPCTUNE_BENCH_GRADERS``,
``MPCTUNE_BENCH_ROUNDS``.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import secrets
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from mpctune.demo.server import LocalService

sys.path.insert(0, str(Path(__file__).parent))
import grading_load  # the grading benchmark's pool of step responses

GRADERS = int(os.environ.get("MPCTUNE_BENCH_GRADERS", "12"))
ROUNDS = int(os.environ.get("MPCTUNE_BENCH_ROUNDS", "25"))
THINK_S = (0.2, 0.6)
DROP_EVERY_S = 3.0
JOB_TIMEOUT_S = 600.0
POSTGRES_ADMIN = os.environ.get(
    "MPCTUNE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
SERVICE_ENV = {
    "MPCTUNE_FAULT_INJECTION": "1",
    "MPCTUNE_WORKER_HEARTBEAT_S": "1",
    "MPCTUNE_WORKER_STALE_S": "8",
}


@dataclass
class Grading:
    """What the load generator saw: first-try latencies [s], accepted (user, key) pairs."""

    latencies: list[float] = field(default_factory=list)
    accepted: set[tuple[str, str]] = field(default_factory=set)
    gave_up: int = 0


def _seed(url: str) -> tuple[dict[str, str], str]:
    """Calibrators (name → token), the pool, and an engineer's token."""
    from mpctune.store import open_store

    store = open_store(url)
    try:
        tokens = {
            f"grader{i:02d}": store.users.create(f"grader{i:02d}", "calibrator")[1]
            for i in range(GRADERS)
        }
        pool = grading_load._trajectories(np.random.default_rng(0))
        store.trajectories.add_many(pool)  # type: ignore[arg-type]
        engineer = store.users.create("bench-engineer", "engineer")[1]
    finally:
        store.close()
    return tokens, engineer


async def _send(
    client: httpx.AsyncClient, method: str, path: str, *, headers: dict[str, str], **kw: object
) -> tuple[httpx.Response | None, float]:
    """The request, retried on 5xx or a dropped connection; (response, first-try latency)."""
    first = -1.0
    for attempt in range(12):
        t0 = time.perf_counter()
        try:
            response = await client.request(method, path, headers=headers, **kw)  # type: ignore[arg-type]
        except httpx.HTTPError:
            response = None
        if first < 0:
            first = time.perf_counter() - t0
        if response is not None and response.status_code < 500:
            return response, first
        await asyncio.sleep(min(0.1 * 2**attempt, 2.0))
    return None, first


async def _grader(
    client: httpx.AsyncClient, name: str, token: str, phase: str, seed: int, out: Grading
) -> None:
    headers = {"Authorization": f"Bearer {token}"}
    rng = np.random.default_rng(seed)
    await asyncio.sleep(float(rng.uniform(0.0, THINK_S[1])))
    for i in range(ROUNDS):
        item, latency = await _send(client, "GET", "/api/v1/labelling/next", headers=headers)
        out.latencies.append(latency)
        if item is None or item.status_code != 200:
            out.gave_up += item is None
            continue
        await asyncio.sleep(float(rng.uniform(*THINK_S)))
        key = f"{phase}-{i}"
        body = {"trajectory_id": item.json()["trajectory_id"], "client_key": key,
                "grade": round(float(rng.uniform(0, 10)), 1)}  # fmt: skip
        posted, latency = await _send(client, "POST", "/api/v1/labels", headers=headers, json=body)
        out.latencies.append(latency)
        if posted is not None and posted.status_code in (200, 201):
            out.accepted.add((name, key))
        else:
            out.gave_up += 1


async def _grade(base: str, tokens: dict[str, str], phase: str) -> Grading:
    out = Grading()
    limits = httpx.Limits(max_connections=GRADERS, max_keepalive_connections=GRADERS)
    async with httpx.AsyncClient(base_url=base, limits=limits, timeout=30.0) as client:
        await asyncio.gather(
            *(
                _grader(client, name, tok, phase, hash((phase, i)) % 2**32, out)
                for i, (name, tok) in enumerate(tokens.items())
            )
        )
    return out


class Jobs:
    """Submit jobs over HTTP (idempotent by client key) and wait for them."""

    def __init__(self, base: str, token: str) -> None:
        self.http = httpx.Client(
            base_url=f"{base}/api/v1", headers={"Authorization": f"Bearer {token}"}, timeout=60
        )

    def _retry(self, method: str, path: str, **kw: object) -> dict[str, object]:
        for attempt in range(20):
            try:
                r = self.http.request(method, path, **kw)  # type: ignore[arg-type]
                if r.status_code < 500:
                    if r.status_code >= 400:
                        raise RuntimeError(f"{method} {path}: {r.status_code} {r.text}")
                    return dict(r.json())
            except httpx.HTTPError:
                pass
            time.sleep(min(0.2 * 2**attempt, 3.0))
        raise RuntimeError(f"{method} {path}: no answer after retries")

    def submit(self, kind: str, params: dict[str, object], key: str) -> int:
        body = {"kind": kind, "params": params, "client_key": key}
        return int(str(self._retry("POST", "/jobs", json=body)["id"]))

    def get(self, job_id: int) -> dict[str, object]:
        return self._retry("GET", f"/jobs/{job_id}")

    def wait(
        self, job_id: int, *, running_only: bool = False, deadline: float | None = None
    ) -> dict[str, object]:
        deadline = deadline or time.monotonic() + JOB_TIMEOUT_S
        while True:
            job = self.get(job_id)
            if job["status"] not in ("queued", "running") or (
                running_only and job["status"] == "running" and float(str(job["progress"])) > 0
            ):
                return job
            if time.monotonic() > deadline:
                return job
            time.sleep(0.5)

    def cancel(self, job_id: int) -> None:
        self._retry("POST", f"/jobs/{job_id}/cancel")


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _drop(url: str, service: LocalService) -> None:
    if url.startswith("sqlite"):
        for pid in [service.pid, *_children(service.pid)]:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGUSR1)
        return
    import psycopg

    with psycopg.connect(url.replace("+psycopg", ""), autocommit=True) as conn:
        conn.execute(
            "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
            "WHERE datname = current_database() AND pid <> pg_backend_pid()"
        )


def _check(url: str, accepted: set[tuple[str, str]]) -> tuple[int, int, int]:
    """(labels lost, duplicates, jobs left queued or running) in the database."""
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.connect() as conn:
        stored = {
            (str(name), str(key))
            for name, key in conn.execute(
                text("SELECT u.name, l.client_key FROM labels l JOIN users u ON u.id = l.user_id")
            )
        }
        duplicates = conn.execute(
            text(
                "SELECT coalesce(sum(n - 1), 0) FROM (SELECT count(*) AS n FROM labels "
                "GROUP BY user_id, client_key) AS per_key"
            )
        ).scalar_one()
        stuck = conn.execute(
            text("SELECT count(*) FROM jobs WHERE status IN ('queued', 'running')")
        ).scalar_one()
    engine.dispose()
    return len(accepted - stored), int(duplicates), int(stuck)


def _p95_ms(g: Grading) -> float:
    return float(np.percentile(np.asarray(g.latencies) * 1e3, 95))


def run(url: str) -> str:
    """All three phases on ``url``; returns the last line."""
    tokens, engineer = _seed(url)
    with (
        tempfile.TemporaryDirectory(prefix="mpctune-reliability-") as work,
        LocalService(Path(work), workers=2, database_url=url, env=SERVICE_ENV) as service,
    ):
        jobs = Jobs(service.base_url, engineer)
        idle = asyncio.run(_grade(service.base_url, tokens, "idle"))
        print(
            f"idle: p95 {_p95_ms(idle):.1f} ms over {len(idle.latencies)} requests "
            f"(load average {os.getloadavg()[0]:.2f})"
        )
        model = jobs.wait(jobs.submit("train", {"ensemble": 1, "seed": 0}, "model"))
        if model["status"] != "succeeded":
            raise RuntimeError(f"training the bench's cost model failed: {model}")
        tune = jobs.submit("tune", {}, "full-tune")  # 12 regions, the default budget
        jobs.wait(tune, running_only=True)
        busy = asyncio.run(_grade(service.base_url, tokens, "busy"))
        state = jobs.get(tune)
        progress = float(str(state["progress"]))
        print(f"busy: p95 {_p95_ms(busy):.1f} ms over {len(busy.latencies)} requests "
              f"(load average {os.getloadavg()[0]:.2f}) "
              f"(tune {state['status']}, {progress:.0%})")  # fmt: skip
        if state["status"] in ("queued", "running"):
            jobs.cancel(tune)
        chaos_jobs = [
            # Closed-loop runs only: what the drops are to hit is the job's writes.
            jobs.submit("generate", {"n_closed_loop": 8, "n_synthetic": 0, "seed": 1}, "c-gen"),
            jobs.submit("train", {"ensemble": 1, "seed": 1, "cost_model_name": "c"}, "c-train"),
            jobs.submit(
                "tune",
                {"regions": [0, 6, 11], "initial_points": 4, "iterations": 4, "restarts": 2},
                "c-tune",
            ),
        ]
        stop, drops = threading.Event(), [0]

        def chaos() -> None:
            while not stop.wait(DROP_EVERY_S):
                _drop(url, service)
                drops[0] += 1

        dropper = threading.Thread(target=chaos, daemon=True)
        dropper.start()
        stormy = asyncio.run(_grade(service.base_url, tokens, "chaos"))
        deadline = time.monotonic() + JOB_TIMEOUT_S  # for all of them together
        finished = [jobs.wait(j, deadline=deadline) for j in chaos_jobs]
        while drops[0] < 10:
            time.sleep(0.2)
        stop.set()
        dropper.join()
        time.sleep(3.0)  # the last drop's retries settle
    ok = sum(j["status"] == "succeeded" for j in finished)
    for job in finished:
        if job["status"] != "succeeded":
            print(
                f"  job {job['id']} {job['kind']}: {job['status']} {job['error']}", file=sys.stderr
            )
    accepted = idle.accepted | busy.accepted | stormy.accepted
    lost, duplicates, stuck = _check(url, accepted)
    print(f"chaos: {drops[0]} drops, {len(stormy.accepted)} grades accepted, "
          f"{stormy.gave_up + busy.gave_up + idle.gave_up} gave up")  # fmt: skip
    return (
        f"reliability drops={drops[0]} jobs_ok={ok}/{len(finished)} labels_lost={lost} "
        f"duplicates={duplicates} stuck_jobs={stuck} "
        f"grading_p95_busy_ms={_p95_ms(busy):.1f} grading_p95_idle_ms={_p95_ms(idle):.1f}"
    )


def main() -> None:
    if os.environ.get("MPCTUNE_BENCH_DB", "postgresql") == "sqlite":
        with tempfile.TemporaryDirectory(prefix="mpctune-bench-") as tmp:
            print(run(f"sqlite:///{tmp}/reliability.db"))
        return
    from sqlalchemy import create_engine, text

    name = f"mpctune_bench_{secrets.token_hex(5)}"
    admin = create_engine(POSTGRES_ADMIN, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        line = run(POSTGRES_ADMIN.rpartition("/")[0] + "/" + name)
    finally:
        with admin.connect() as conn:
            conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()
    print(line)


if __name__ == "__main__":
    main()
