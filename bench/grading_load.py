"""Grading API under load: 50 concurrent calibrators, each fetching and grading 40 items.

For SQLite and for PostgreSQL in turn: a fresh database is seeded with 50 calibrators and a
pool of 240 step responses (20 per region, 251 samples each), ``mpctune serve --no-worker``
is started on a free loopback port, and 50 asyncio clients each run 40 rounds of
``GET /labelling/next`` + ``POST /labels``, looking at each item for a think time drawn
uniformly from ``MPCTUNE_BENCH_THINK_S`` (default ``0.5,1.5`` seconds; real calibrators take
several seconds per grade, so this is ~5× denser than people) before grading it. One
submission in ten is sent twice with the same client key (a client retry), which must not
store a second label. Each grader starts after a random delay within the think time, and the
server is warmed up by one unmeasured request per endpoint. ``MPCTUNE_BENCH_THINK_S=0,0``
turns the think time off: a saturation test whose latencies are then queueing time, not
service time. The machine's load average is printed: on a shared 2-core machine the
latencies measure the contention as much as the service (server CPU per request is printed
beside them).

Latencies are measured at the client, per request, over both endpoints; the figure is the
95th percentile. Afterwards the database is checked: labels stored (expected 2000) and
duplicates (rows beyond the first per (user, client key), expected 0).

Last line:
``grading p95_ms_sqlite=<…> p95_ms_postgres=<…> labels_expected=2000 labels_stored=<…>
duplicates=<…>``, where labels_stored is the smaller of the two runs' counts and duplicates
the larger (each run is printed on its own line before).

Environment: ``MPCTUNE_TEST_POSTGRES_URL`` (default
``postgresql+psycopg://postgres@127.0.0.1:5432/test``) is the server's maintenance database
through which a randomly named database is created and dropped.
"""

from __future__ import annotations

import asyncio
import os
import secrets
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np

from mpctune.demo.server import LocalService

GRADERS = 50
ROUNDS = 40
POOL_PER_REGION = 20
N_SAMPLES = 251
RETRY_EVERY = 10
THINK_S = tuple(float(v) for v in os.environ.get("MPCTUNE_BENCH_THINK_S", "0.5,1.5").split(","))
POSTGRES_ADMIN = os.environ.get(
    "MPCTUNE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)


@dataclass
class RunResult:
    p95_ms: float
    median_ms: float
    labels_stored: int
    duplicates: int
    errors: int
    requests_per_s: float
    server_cpu_ms: float


def _trajectories(rng: np.random.Generator) -> list[object]:
    from mpctune.store import TrajectoryIn

    t = np.linspace(0.0, 5.0, N_SAMPLES)
    items: list[object] = []
    for region in range(12):
        for k in range(POOL_PER_REGION):
            tau, zeta = rng.uniform(0.1, 1.0, size=2)
            rise = 1.0 - np.exp(-t / tau) * np.cos(2.0 * np.pi * zeta * t)
            y_norm = np.column_stack([rise, rise * rng.uniform(0.9, 1.1)])
            y0, ref = np.array([110e3, 0.12]), np.array([140e3, 0.18])
            items.append(
                TrajectoryIn(
                    region=region,
                    source="synthetic",
                    t=t,
                    y_norm=y_norm,
                    y_phys=y0 + y_norm * (ref - y0),
                    reference=ref,
                    y0=y0,
                    feature_set="extended",
                    feature_version=1,
                    features=rng.uniform(0.0, 1.0, 13),
                    key=f"bench:{region}:{k}",
                )
            )
    return items


def _seed(url: str) -> list[str]:
    from mpctune.store import open_store

    store = open_store(url)
    try:
        tokens = [store.users.create(f"grader{i:02d}", "calibrator")[1] for i in range(GRADERS)]
        store.trajectories.add_many(_trajectories(np.random.default_rng(0)))  # type: ignore[arg-type]
    finally:
        store.close()
    return tokens


def _process_cpu_s(pid: int) -> float:
    """User + system CPU time of a process (and its reaped children) [s], from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = sum(int(v) for v in fields[11:15])
    return ticks / os.sysconf("SC_CLK_TCK")


async def _grader(
    client: httpx.AsyncClient, token: str, index: int, latencies: list[float], errors: list[str]
) -> None:
    headers = {"Authorization": f"Bearer {token}"}
    rng = np.random.default_rng(index)
    # Calibrators do not all press "start" in the same millisecond.
    await asyncio.sleep(float(rng.uniform(0.0, THINK_S[1])))
    for i in range(ROUNDS):
        t0 = time.perf_counter()
        item = await client.get("/api/v1/labelling/next", headers=headers)
        latencies.append(time.perf_counter() - t0)
        if item.status_code != 200:
            errors.append(f"next {item.status_code}")
            continue
        await asyncio.sleep(float(rng.uniform(*THINK_S)))
        body = {
            "trajectory_id": item.json()["trajectory_id"],
            "grade": round(float(rng.uniform(0, 10)), 1),
            "client_key": f"g{index}-r{i}",
            "time_taken_ms": int(rng.integers(800, 9000)),
        }
        sends = 2 if i % RETRY_EVERY == RETRY_EVERY - 1 else 1
        for _ in range(sends):
            t0 = time.perf_counter()
            posted = await client.post("/api/v1/labels", json=body, headers=headers)
            latencies.append(time.perf_counter() - t0)
            if posted.status_code not in (200, 201):
                errors.append(f"submit {posted.status_code}")


async def _warm_up(client: httpx.AsyncClient, token: str) -> None:
    """Touch the endpoints once (lazy imports, first queries) without storing anything."""
    headers = {"Authorization": f"Bearer {token}"}
    await client.get("/api/v1/labelling/next", headers=headers)
    await client.post("/api/v1/labels", json={}, headers=headers)  # 422, stores nothing


async def _load(base: str, tokens: list[str]) -> tuple[list[float], list[str]]:
    latencies: list[float] = []
    errors: list[str] = []
    limits = httpx.Limits(max_connections=GRADERS, max_keepalive_connections=GRADERS)
    async with httpx.AsyncClient(base_url=base, limits=limits, timeout=30.0) as client:
        await _warm_up(client, tokens[0])
        await asyncio.gather(
            *(_grader(client, tok, i, latencies, errors) for i, tok in enumerate(tokens))
        )
    return latencies, errors


def _stored(url: str) -> tuple[int, int]:
    from sqlalchemy import create_engine, text

    engine = create_engine(url)
    with engine.connect() as conn:
        stored = int(conn.execute(text("SELECT count(*) FROM labels")).scalar_one())
        dup = conn.execute(
            text(
                "SELECT coalesce(sum(n - 1), 0) FROM (SELECT count(*) AS n FROM labels "
                "GROUP BY user_id, client_key) AS per_key"
            )
        ).scalar_one()
    engine.dispose()
    return stored, int(dup)


def run(url: str) -> RunResult:
    """Seed ``url``, serve it, load it, check it."""
    tokens = _seed(url)
    with (
        tempfile.TemporaryDirectory(prefix="mpctune-grading-") as work,
        LocalService(Path(work), workers=0, database_url=url) as service,
    ):
        started, cpu0 = time.perf_counter(), _process_cpu_s(service.pid)
        latencies, errors = asyncio.run(_load(service.base_url, tokens))
        elapsed, cpu = time.perf_counter() - started, _process_cpu_s(service.pid) - cpu0
    stored, duplicates = _stored(url)
    ms = np.asarray(latencies) * 1e3
    if errors:
        print(f"  {len(errors)} failed requests, e.g. {errors[:3]}", file=sys.stderr)
    return RunResult(
        float(np.percentile(ms, 95)),
        float(np.median(ms)),
        stored,
        duplicates,
        len(errors),
        len(latencies) / elapsed,
        1e3 * cpu / max(len(latencies), 1),
    )


def _postgres_database() -> tuple[str, str] | None:
    from sqlalchemy import create_engine, text
    from sqlalchemy.exc import OperationalError

    name = f"mpctune_bench_{secrets.token_hex(5)}"
    admin = create_engine(POSTGRES_ADMIN, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.execute(text(f'CREATE DATABASE "{name}"'))
    except OperationalError as exc:
        if os.environ.get("CI", "").strip().lower() in ("true", "1", "yes"):
            sys.exit(
                f"PostgreSQL unavailable at {POSTGRES_ADMIN} (CI=true: this run needs it): {exc}"
            )
        print(f"PostgreSQL unavailable, its run is skipped: {exc}", file=sys.stderr)
        return None
    finally:
        admin.dispose()
    return POSTGRES_ADMIN.rpartition("/")[0] + "/" + name, name


def _drop_postgres(name: str) -> None:
    from sqlalchemy import create_engine, text

    admin = create_engine(POSTGRES_ADMIN, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    admin.dispose()


def _report(name: str, r: RunResult) -> None:
    print(
        f"{name}: median {r.median_ms:.1f} ms, p95 {r.p95_ms:.1f} ms, "
        f"{r.requests_per_s:.0f} requests/s, server CPU {r.server_cpu_ms:.1f} ms/request, "
        f"stored {r.labels_stored}, "
        f"duplicates {r.duplicates}, failed requests {r.errors}"
    )


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="mpctune-bench-") as tmp:
        sqlite = run(f"sqlite:///{tmp}/grading.db")
    print(
        f"think time {THINK_S[0]}–{THINK_S[1]} s per item, {GRADERS} graders × {ROUNDS}, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs at start"
    )
    _report("sqlite", sqlite)
    pg_db = _postgres_database()
    postgres: RunResult | None = None
    if pg_db is not None:
        try:
            postgres = run(pg_db[0])
        finally:
            _drop_postgres(pg_db[1])
        _report("postgres", postgres)
    expected = GRADERS * ROUNDS
    runs = [r for r in (sqlite, postgres) if r is not None]
    stored = min(r.labels_stored for r in runs)
    duplicates = max(r.duplicates for r in runs)
    pg_p95 = f"{postgres.p95_ms:.1f}" if postgres is not None else "nan"
    print(
        f"grading p95_ms_sqlite={sqlite.p95_ms:.1f} p95_ms_postgres={pg_p95} "
        f"labels_expected={expected} labels_stored={stored} duplicates={duplicates}"
    )


if __name__ == "__main__":
    main()
