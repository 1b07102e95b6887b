"""Durable jobs on DBOS Transact: generate, train, tune, validate.

The API process calls :func:`submit_job` and :func:`cancel_job` (``mpctune.jobs.service``),
which only write rows: the job in ``store.jobs`` and its workflow in the DBOS system
database. Worker processes (``mpctune worker``, or the local workers of ``mpctune serve``)
dequeue and run them (:mod:`mpctune.jobs.workflows`). A job is one orchestrating workflow
plus CPU-bound task workflows — for ``tune`` one per (region, restart) — whose results are
written under unique keys, so a worker killed at any point resumes, on restart, without
losing or duplicating a result.

Public API: :func:`submit_job`, :func:`cancel_job`, :class:`JobKind`, the parameter models
(:class:`GenerateParams`, :class:`TrainParams`, :class:`TuneParams`,
:class:`ValidateParams`, :func:`validate_params`), :func:`system_database_url`,
:class:`EngineConfig`, :func:`run_worker`, :class:`JobCancelledError`.
Importing this package does not import DBOS or the numerical core.
"""

from mpctune.jobs.engine import EngineConfig, JobEngineError, system_database_url
from mpctune.jobs.params import (
    GenerateParams,
    JobKind,
    TrainParams,
    TuneParams,
    ValidateParams,
    validate_params,
)
from mpctune.jobs.progress import JobCancelledError
from mpctune.jobs.service import cancel_job, submit_job
from mpctune.jobs.worker import run_worker

__all__ = [
    "EngineConfig",
    "GenerateParams",
    "JobCancelledError",
    "JobEngineError",
    "JobKind",
    "TrainParams",
    "TuneParams",
    "ValidateParams",
    "cancel_job",
    "run_worker",
    "submit_job",
    "system_database_url",
    "validate_params",
]
