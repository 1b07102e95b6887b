"""``mpctune serve --seed-demo``: demo users and a first batch of trajectories to grade."""

from __future__ import annotations

from collections.abc import Iterator

from mpctune.jobs.service import submit_job
from mpctune.store import Role, Store

DEMO_USERS = (("admin", Role.ADMIN), ("engineer", Role.ENGINEER), ("calibrator", Role.CALIBRATOR))


def seed_demo(store: Store) -> Iterator[str]:
    """Create the demo users (once) and, if nothing is there to grade, a generate job.

    Tokens are shown once, here: only their hashes are stored.

    Yields
    ------
    str
        Lines to print: each new user's name, role and token, and the queued job.
    """
    if not store.users.list():
        for name, role in DEMO_USERS:
            user, token = store.users.create(name, role)
            yield f"demo user {user.name} ({user.role.value}): token {token}"
        admin = store.users.list()[0]
    else:
        admin = store.users.list()[0]
        yield "demo users exist already (their tokens were printed when they were created)"
    if store.trajectories.count() == 0 and not store.jobs.list(kind="generate"):
        job = submit_job(store, kind="generate", params={}, submitted_by=admin.id)
        yield f"queued generate job {job.id}: trajectories to grade appear as it runs"
