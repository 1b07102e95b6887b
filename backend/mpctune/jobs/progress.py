"""Progress reporting and cooperative cancellation for code running inside a job.

A long computation (a tuning run, a training run) receives a :class:`ProgressReporter` as
its progress callback. Each call records the fraction and message in ``store.jobs``
(throttled, so a tight loop does not hammer the database) and checks whether the job was
cancelled, raising :class:`JobCancelledError` so the computation stops at its next
progress point instead of running to the end.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

from mpctune.errors import MpctuneError
from mpctune.store.records import JobRecord, JobStatus


class JobCancelledError(MpctuneError):
    """The job was cancelled while this code was running for it."""


class JobsRepository(Protocol):
    """The part of ``store.jobs`` the progress reporter needs."""

    def get(self, job_id: int) -> JobRecord: ...

    def update(
        self, job_id: int, *, progress: float | None = None, message: str | None = None
    ) -> JobRecord: ...


def is_cancelled(job: JobRecord) -> bool:
    """Whether a cancel was requested for ``job`` or it is already cancelled."""
    return job.cancel_requested or job.status is JobStatus.CANCELLED


class ProgressReporter:
    """Records a job's progress and raises :class:`JobCancelledError` once it is cancelled.

    Parameters
    ----------
    jobs : store.jobs
        The jobs repository.
    job_id : int
        The job the work belongs to.
    span : (float, float)
        The part of the job's overall progress this piece of work covers: a fraction ``f``
        reported here is recorded as ``span[0] + f·(span[1] − span[0])``.
    record : bool
        Whether to write progress at all (tasks running in parallel leave it to their
        parent and only check for cancellation).
    min_interval_s : float
        Least time between two database round trips [s]; calls in between are free.
    clock : callable
        Monotonic clock [s] (injectable for tests).
    """

    def __init__(
        self,
        jobs: JobsRepository,
        job_id: int,
        *,
        span: tuple[float, float] = (0.0, 1.0),
        record: bool = True,
        min_interval_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._jobs = jobs
        self.job_id = job_id
        self._span = span
        self._record = record
        self._min_interval_s = min_interval_s
        self._clock = clock
        self._last = -float("inf")

    def __call__(self, fraction: float, message: str = "") -> None:
        """Report ``fraction`` ∈ [0, 1] of this work done; raises if the job was cancelled."""
        now = self._clock()
        if now - self._last < self._min_interval_s:
            return
        self._last = now
        self.check_cancelled()
        if self._record:
            lo, hi = self._span
            overall = lo + min(max(fraction, 0.0), 1.0) * (hi - lo)
            self._jobs.update(self.job_id, progress=overall, message=message or None)

    def check_cancelled(self) -> None:
        """Raise :class:`JobCancelledError` if the job was cancelled."""
        if is_cancelled(self._jobs.get(self.job_id)):
            raise JobCancelledError(f"job {self.job_id} was cancelled")
