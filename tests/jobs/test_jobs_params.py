"""Job parameter validation, the system database derivation and progress reporting."""

from __future__ import annotations

from dataclasses import replace

import pytest

from mpctune.errors import InvalidInputError
from mpctune.jobs.engine import system_database_url, workflow_id_for
from mpctune.jobs.params import GenerateParams, TuneParams, validate_params
from mpctune.jobs.progress import JobCancelledError, ProgressReporter
from mpctune.store import JobRecord, JobStatus


def test_defaults_follow_the_api_contract() -> None:
    tune = validate_params("tune", None)
    assert isinstance(tune, TuneParams)
    assert (tune.preset, tune.n_initial, tune.iterations, tune.seed) == ("default", 20, 50, 0)
    assert tune.region_indices() == list(range(12))
    gen = validate_params("generate", {})
    assert isinstance(gen, GenerateParams)
    assert (gen.n_closed_loop, gen.n_synthetic) == (40, 20)


@pytest.mark.parametrize(
    ("kind", "params", "field"),
    [
        ("tune", {"regions": [12]}, "params.regions"),
        ("tune", {"regions": [1, 1]}, "params.regions"),
        ("tune", {"preset": "fast"}, "params.preset"),
        ("tune", {"iterations": -1}, "params.iterations"),
        ("train", {"ensemble": 0}, "params.ensemble"),
        ("train", {"bogus": 1}, "params.bogus"),
        ("validate", {}, "params.controller_set_id"),
        ("validate", {"controller_set_id": 1, "plant": "mars"}, "params.plant"),
        ("generate", {"n_closed_loop": 0, "n_synthetic": 0}, "params:"),
        ("launch", {}, "kind:"),
    ],
)
def test_invalid_params_name_the_field(kind: str, params: dict[str, object], field: str) -> None:
    with pytest.raises(InvalidInputError, match=field):
        validate_params(kind, params)


def test_system_database_beside_the_sqlite_file_or_in_postgres() -> None:
    assert (
        system_database_url("sqlite:////srv/data/app.db") == "sqlite:////srv/data/app.dbos.sqlite"
    )
    pg = "postgresql+psycopg://u:pw@db:5432/mpctune"
    assert system_database_url(pg) == pg
    assert system_database_url(pg, "sqlite:///x.sqlite") == "sqlite:///x.sqlite"
    with pytest.raises(InvalidInputError, match="in-memory"):
        system_database_url("sqlite://")
    assert workflow_id_for(7) == "mpctune-job-7"


class _Jobs:
    """An in-memory stand-in for store.jobs recording progress writes."""

    def __init__(self, job: JobRecord) -> None:
        self.job = job
        self.writes: list[tuple[float | None, str | None]] = []

    def get(self, job_id: int) -> JobRecord:
        return self.job

    def update(
        self, job_id: int, *, progress: float | None = None, message: str | None = None
    ) -> JobRecord:
        self.writes.append((progress, message))
        return self.job


def _job(**changes: object) -> JobRecord:
    from datetime import UTC, datetime

    base = JobRecord(
        id=1, kind="tune", params={}, status=JobStatus.RUNNING, progress=0.0, message="",
        error=None, result=None, workflow_id=None, cancel_requested=False, submitted_by=None,
        created_at=datetime.now(UTC), started_at=None, finished_at=None,
    )  # fmt: skip
    return replace(base, **changes)  # type: ignore[arg-type]


def test_progress_is_mapped_into_its_span_and_throttled() -> None:
    jobs = _Jobs(_job())
    now = [0.0]
    report = ProgressReporter(jobs, 1, span=(0.5, 1.0), min_interval_s=1.0, clock=lambda: now[0])
    report(0.5, "half")
    report(0.9, "too soon")  # within the interval: no write
    now[0] = 2.0
    report(2.0, "clipped")
    assert jobs.writes == [(0.75, "half"), (1.0, "clipped")]


def test_progress_raises_once_cancel_is_requested() -> None:
    jobs = _Jobs(_job())
    report = ProgressReporter(jobs, 1, min_interval_s=0.0)
    report(0.1)
    jobs.job = _job(cancel_requested=True)
    with pytest.raises(JobCancelledError):
        report(0.2)
    assert len(jobs.writes) == 1
