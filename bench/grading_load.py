"""Grading API under load: 50 concurrent calibrators, each fetching and grading 40 items.

For SQLite and for PostgreSQL in turn: a fresh database is seeded with 50 calibrators and a
pool of 240 step responses (20 per region, 251 samples each), ``mpctune serve --no-worker``
is started on a free loopback port, and 50 asyncio clients each run 40 rounds of
``GET /labelling/next`` + ``POST /labels``, looking at each item for a think time drawn
uniformly from ``MPCTUNE_BENCH_THINK_S`` (default ``0.5,1.5`` seconds; real calibrators take
several seconds per grade, so this is ~5× denser than people) before grading it. One
submission in ten is sent twice with the same client key (a client retry), which must not
store a second label. Each grader starts after a random delay within the think time, and the
server is warmed up by one unmeasured request per endpoint. The machine's load average is
printed: on a shared 2-core machine the latencies measure the contention as much as the
service (server CPU per request is printed beside them).

Latencies are measured at the client, per request, over both endpoints; the figure is the
95th percentile, and the request rate the run achieved (requests / elapsed) is printed with it.
A 409 answer counts as a *conflict* (the store refused the grade: a one-grade-per-response or
client-key clash; none is expected, as each grader has one request in flight), any other
non-2xx answer or transport error (timeout, reset) as *failed*.  Afterwards the database is
checked: labels stored against the labels the server acknowledged (201 or an idempotent 200
of a first submission; ``lost`` = acknowledged − stored) and duplicates (rows beyond the first
per (user, client key): the schema's unique constraint makes this 0 by construction, printed
for completeness, not as a result).

Saturation: on the same server and database, after ``SETTLE_S`` idle seconds, an open-loop
generator offers grading rounds (``GET /labelling/next`` + ``POST /labels``, no think time)
at stepped rates ``SATURATION_STEPS`` [requests/s] for ``STEP_S`` seconds each (at least
``MIN_STEP_REQUESTS`` requests), spread round-robin over the graders (a grader whose previous
round is still running delays the new one, and that wait is part of the measured latency, so
an overloaded server cannot hide its queue).  It stops once two consecutive steps have a p95
over ``P95_LIMIT_MS`` = 50 ms (one step over it alone, on a shared machine, may be noise); the
saturation throughput is the offered rate at which p95 crosses 50 ms there, interpolated
linearly between the step before and the first of those two (``<1`` when even the first
step is over; ``>=<last>`` when none is).

Last line (failed and conflicts summed over every request of both phases and backends)::

    grading rate_rps_sqlite=<…> p95_ms_sqlite=<…> saturation_rps_sqlite=<…>
    rate_rps_postgres=<…> p95_ms_postgres=<…> saturation_rps_postgres=<…> failed=<n>
    conflicts=<n> labels_expected=2000 labels_stored=<…> lost=<…>

where labels_stored is the smaller of the two think-time runs' counts and lost the larger.
Without PostgreSQL the postgres run is skipped (its fields ``nan``) unless ``CI=true``, where
that is an error.

Measured 2026-12-17 (shared 2-core machine, load average 5–10, PostgreSQL shared with other
test suites): SQLite ran at 85.8 requests/s with think time, p95 82.9 ms, saturation 35
requests/s (p95 30.9 ms at 30/s, 71.0 ms at 40/s, 1.9 s at 60/s); PostgreSQL ran at 66.9
requests/s, p95 837.7 ms, and its p95 was over 50 ms already at 1 request/s (57.9 ms; 80.3 ms
at 2/s) with 4.0 ms of server CPU per request, so ``saturation_rps_postgres=<1``; no request
failed or conflicted, 2000 labels acknowledged and stored on each.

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from mpctune.demo.server import LocalService

GRADERS = 50
ROUNDS = 40
POOL_PER_REGION = 20
N_SAMPLES = 251
RETRY_EVERY = 10
_THINK = [float(v) for v in os.environ.get("MPCTUNE_BENCH_THINK_S", "0.5,1.5").split(",")]
THINK_S = (_THINK[0], _THINK[1])
POSTGRES_ADMIN = os.environ.get(
    "MPCTUNE_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test"
)
#: Offered request rates of the saturation steps [requests/s] (each round is two requests).
SATURATION_STEPS = (1, 2, 5, 10, 20, 30, 40, 60, 80, 100, 130, 160, 200, 250, 300, 400)
STEP_S = 6.0
#: Fewest requests of a step (low rates run longer than STEP_S so the p95 means something).
MIN_STEP_REQUESTS = 40
#: Idle time between the think-time run and the steps (the server finishes its own work).
SETTLE_S = 5.0
P95_LIMIT_MS = 50.0


@dataclass
class Tally:
    """Client-side record of one phase: latencies [s] and what the answers were."""

    latencies: list[float] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    conflicts: int = 0
    acked: set[tuple[int, str]] = field(default_factory=set)

    def answer(self, kind: str, status: int) -> bool:
        """Count an answer; True when it succeeded."""
        if status == 409:
            self.conflicts += 1
        elif not 200 <= status < 300:
            self.failed.append(f"{kind} {status}")
        return 200 <= status < 300

    def p95_ms(self) -> float:
        return float(np.percentile(np.asarray(self.latencies) * 1e3, 95))


@dataclass
class RunResult:
    p95_ms: float
    median_ms: float
    labels_stored: int
    labels_acked: int
    duplicates: int
    failed: int
    conflicts: int
    requests_per_s: float
    server_cpu_ms: float


@dataclass
class Step:
    offered_rps: float
    achieved_rps: float
    p95_ms: float
    failed: int
    conflicts: int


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


async def _request(
    client: httpx.AsyncClient, method: str, path: str, tally: Tally, since: float, **kw: Any
) -> httpx.Response | None:
    """One request; its latency counts from ``since`` (perf_counter) to the answer."""
    try:
        response = await client.request(method, path, **kw)
    except httpx.HTTPError as exc:  # timeouts, resets: failed, never dropped silently
        tally.latencies.append(time.perf_counter() - since)
        tally.failed.append(f"{method} {type(exc).__name__}")
        return None
    tally.latencies.append(time.perf_counter() - since)
    return response if tally.answer(f"{method} {path}", response.status_code) else None


async def _round(
    client: httpx.AsyncClient,
    headers: dict[str, str],
    index: int,
    key: str,
    rng: np.random.Generator,
    tally: Tally,
    *,
    since: float,
    think: tuple[float, float] = (0.0, 0.0),
    sends: int = 1,
) -> None:
    """``GET /labelling/next``, look at it for ``think`` s, ``POST /labels`` (``sends`` times)."""
    item = await _request(client, "GET", "/api/v1/labelling/next", tally, since, headers=headers)
    if item is None:
        return
    if think[1] > 0:
        await asyncio.sleep(float(rng.uniform(*think)))
    body = {
        "trajectory_id": item.json()["trajectory_id"],
        "grade": round(float(rng.uniform(0, 10)), 1),
        "client_key": key,
        "time_taken_ms": int(rng.integers(800, 9000)),
    }
    for _ in range(sends):
        t0 = time.perf_counter()
        posted = await _request(
            client, "POST", "/api/v1/labels", tally, t0, json=body, headers=headers
        )
        if posted is not None:
            tally.acked.add((index, key))


async def _grader(client: httpx.AsyncClient, token: str, index: int, tally: Tally) -> None:
    headers = {"Authorization": f"Bearer {token}"}
    rng = np.random.default_rng(index)
    # Calibrators do not all press "start" in the same millisecond.
    await asyncio.sleep(float(rng.uniform(0.0, THINK_S[1])))
    for i in range(ROUNDS):
        sends = 2 if i % RETRY_EVERY == RETRY_EVERY - 1 else 1
        await _round(
            client, headers, index, f"g{index}-r{i}", rng, tally,
            since=time.perf_counter(), think=THINK_S, sends=sends,
        )  # fmt: skip


async def _warm_up(client: httpx.AsyncClient, token: str) -> None:
    """Touch the endpoints once (lazy imports, first queries) without storing anything."""
    headers = {"Authorization": f"Bearer {token}"}
    await client.get("/api/v1/labelling/next", headers=headers)
    await client.post("/api/v1/labels", json={}, headers=headers)  # 422, stores nothing


def _client(base: str) -> httpx.AsyncClient:
    limits = httpx.Limits(max_connections=GRADERS, max_keepalive_connections=GRADERS)
    return httpx.AsyncClient(base_url=base, limits=limits, timeout=30.0)


async def _load(base: str, tokens: list[str]) -> Tally:
    tally = Tally()
    async with _client(base) as client:
        await _warm_up(client, tokens[0])
        await asyncio.gather(*(_grader(client, tok, i, tally) for i, tok in enumerate(tokens)))
    return tally


async def _step(client: httpx.AsyncClient, tokens: list[str], rate: float, n: int) -> Step:
    """Offer ``rate`` requests/s (rate/2 rounds/s) for STEP_S seconds, round-robin."""
    tally = Tally()
    locks = [asyncio.Lock() for _ in tokens]
    rngs = [np.random.default_rng((n, i)) for i in range(len(tokens))]

    async def one(j: int, scheduled: float) -> None:
        g = j % len(tokens)
        async with locks[g]:  # one round per grader at a time; waiting counts as latency
            headers = {"Authorization": f"Bearer {tokens[g]}"}
            await _round(client, headers, g, f"s{n}-{j}", rngs[g], tally, since=scheduled)

    rounds = max(round(rate / 2.0 * STEP_S), MIN_STEP_REQUESTS // 2)
    start = time.perf_counter()
    tasks = []
    for j in range(rounds):
        scheduled = start + j / (rate / 2.0)
        await asyncio.sleep(max(0.0, scheduled - time.perf_counter()))
        tasks.append(asyncio.create_task(one(j, scheduled)))
    await asyncio.gather(*tasks)
    elapsed = time.perf_counter() - start
    return Step(
        rate, len(tally.latencies) / elapsed, tally.p95_ms(), len(tally.failed), tally.conflicts
    )


async def _saturation(base: str, tokens: list[str], label: str) -> list[Step]:
    steps: list[Step] = []
    await asyncio.sleep(SETTLE_S)
    async with _client(base) as client:
        for n, rate in enumerate(SATURATION_STEPS):
            step = await _step(client, tokens, float(rate), n)
            steps.append(step)
            print(
                f"  {label} offered {rate} requests/s: achieved {step.achieved_rps:.1f}/s, "
                f"p95 {step.p95_ms:.1f} ms, failed {step.failed}, conflicts {step.conflicts}, "
                f"load {os.getloadavg()[0]:.1f}",
                flush=True,
            )
            if _crossing(steps) is not None:
                break
    return steps


def _crossing(steps: list[Step]) -> int | None:
    """First step over the limit that the next step confirms (or the last step, if over)."""
    over = [s.p95_ms > P95_LIMIT_MS for s in steps]
    for k, o in enumerate(over):
        if o and (k + 1 < len(over) and over[k + 1]):
            return k
    return None


def saturation_rps(steps: list[Step]) -> str:
    """Offered rate at which p95 crosses P95_LIMIT_MS (linear between the bracketing steps)."""
    k = _crossing(steps)
    if k is None:
        k = len(steps) - 1 if steps[-1].p95_ms > P95_LIMIT_MS else None
    if k is None:
        return f">={steps[-1].offered_rps:g}"
    if k == 0:
        return f"<{steps[0].offered_rps:g}"
    a, b = steps[k - 1], steps[k]
    # (a may itself be an isolated step over the limit: then the crossing is at a)
    frac = min(max((P95_LIMIT_MS - a.p95_ms) / (b.p95_ms - a.p95_ms), 0.0), 1.0)
    return f"{a.offered_rps + frac * (b.offered_rps - a.offered_rps):.0f}"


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


def run(url: str, label: str) -> tuple[RunResult, list[Step]]:
    """Seed ``url``, serve it, load it with think time, check it, then step to saturation."""
    tokens = _seed(url)
    with (
        tempfile.TemporaryDirectory(prefix="mpctune-grading-") as work,
        LocalService(Path(work), workers=0, database_url=url) as service,
    ):
        started, cpu0 = time.perf_counter(), _process_cpu_s(service.pid)
        tally = asyncio.run(_load(service.base_url, tokens))
        elapsed, cpu = time.perf_counter() - started, _process_cpu_s(service.pid) - cpu0
        stored, duplicates = _stored(url)
        steps = asyncio.run(_saturation(service.base_url, tokens, label))
    ms = np.asarray(tally.latencies) * 1e3
    if tally.failed:
        print(f"  {len(tally.failed)} failed requests, e.g. {tally.failed[:3]}", file=sys.stderr)
    result = RunResult(
        p95_ms=float(np.percentile(ms, 95)),
        median_ms=float(np.median(ms)),
        labels_stored=stored,
        labels_acked=len(tally.acked),
        duplicates=duplicates,
        failed=len(tally.failed),
        conflicts=tally.conflicts,
        requests_per_s=len(tally.latencies) / elapsed,
        server_cpu_ms=1e3 * cpu / max(len(tally.latencies), 1),
    )
    return result, steps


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


def _report(name: str, r: RunResult, steps: list[Step]) -> None:
    print(
        f"{name}: ran at {r.requests_per_s:.1f} requests/s (think time), median "
        f"{r.median_ms:.1f} ms, p95 {r.p95_ms:.1f} ms, server CPU {r.server_cpu_ms:.1f} "
        f"ms/request, acknowledged {r.labels_acked}, stored {r.labels_stored}, failed "
        f"{r.failed}, conflicts {r.conflicts}, duplicates {r.duplicates} (schema-enforced); "
        f"saturation {saturation_rps(steps)} requests/s at p95 {P95_LIMIT_MS:g} ms"
    )


def main() -> None:
    print(
        f"think time {THINK_S[0]}–{THINK_S[1]} s per item, {GRADERS} graders × {ROUNDS}, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs at start"
    )
    results: dict[str, tuple[RunResult, list[Step]]] = {}
    with tempfile.TemporaryDirectory(prefix="mpctune-bench-") as tmp:
        results["sqlite"] = run(f"sqlite:///{tmp}/grading.db", "sqlite")
    _report("sqlite", *results["sqlite"])
    pg_db = _postgres_database()
    if pg_db is not None:
        try:
            results["postgres"] = run(pg_db[0], "postgres")
        finally:
            _drop_postgres(pg_db[1])
        _report("postgres", *results["postgres"])
    print(f"load average at end {os.getloadavg()[0]:.1f}")
    fields = []
    for name in ("sqlite", "postgres"):
        if name in results:
            r, steps = results[name]
            rate, p95, sat = f"{r.requests_per_s:.1f}", f"{r.p95_ms:.1f}", saturation_rps(steps)
        else:
            rate = p95 = sat = "nan"
        fields.append(f"rate_rps_{name}={rate} p95_ms_{name}={p95} saturation_rps_{name}={sat}")
    runs = [r for r, _ in results.values()]
    stepped = [s for _, steps in results.values() for s in steps]
    failed = sum(r.failed for r in runs) + sum(s.failed for s in stepped)
    conflicts = sum(r.conflicts for r in runs) + sum(s.conflicts for s in stepped)
    print(
        f"grading {' '.join(fields)} failed={failed} conflicts={conflicts} "
        f"labels_expected={GRADERS * ROUNDS} labels_stored={min(r.labels_stored for r in runs)} "
        f"lost={max(r.labels_acked - r.labels_stored for r in runs)}"
    )


if __name__ == "__main__":
    main()
