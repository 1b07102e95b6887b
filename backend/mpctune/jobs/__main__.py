"""``python -m mpctune.jobs``: one worker process (what ``mpctune worker`` runs).

``mpctune serve`` starts its local workers this way, so they do not depend on the
``mpctune`` console script being on ``PATH``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence

from mpctune.jobs.engine import EngineConfig
from mpctune.jobs.worker import default_executor_id, run_worker


def worker_command() -> list[str]:
    """The argv prefix that starts a worker with this interpreter."""
    return [sys.executable, "-m", "mpctune.jobs"]


def run_from_settings(
    *,
    slot: int = 0,
    executor_id: str | None,
    log_level: str,
    adopt: Sequence[str] = (),
    exit_with_parent: bool = False,
) -> None:
    """Run a worker configured from :func:`mpctune.settings.get_settings`.

    Parameters
    ----------
    slot : int
        Worker slot on this host; names the default executor id.
    executor_id : str or None
        Explicit executor id (unique among live workers).
    log_level : str
        Log level of the worker and of DBOS.
    adopt : sequence of str
        Executor ids of dead workers whose pending jobs this one takes over.
    exit_with_parent : bool
        Stop when the parent process dies.
    """
    from mpctune.jobs.engine import system_database_url
    from mpctune.settings import get_settings

    settings = get_settings()
    settings.export_environment()
    logging.basicConfig(level=log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    config = EngineConfig(
        system_url=system_database_url(settings.database_url, settings.dbos_system_database_url),
        executor_id=executor_id or default_executor_id(slot),
    )
    run_worker(
        settings.database_url,
        config,
        log_level=log_level,
        adopt_executors=adopt,
        exit_with_parent=exit_with_parent,
        heartbeat_s=settings.worker_heartbeat_s,
        stale_s=settings.worker_stale_s,
    )


def main(argv: list[str] | None = None) -> None:
    """Parse ``--slot``, ``--executor-id``, ``--log-level``, ``--adopt`` and run the worker."""
    parser = argparse.ArgumentParser(prog="python -m mpctune.jobs", description=__doc__)
    parser.add_argument("--slot", type=int, default=0)
    parser.add_argument("--executor-id", default=None)
    parser.add_argument("--log-level", default="warning")
    parser.add_argument("--adopt", action="append", default=[], metavar="EXECUTOR_ID")
    parser.add_argument("--exit-with-parent", action="store_true")
    ns = parser.parse_args(argv)
    run_from_settings(
        slot=ns.slot,
        executor_id=ns.executor_id,
        log_level=ns.log_level,
        adopt=ns.adopt,
        exit_with_parent=ns.exit_with_parent,
    )


if __name__ == "__main__":
    main()
