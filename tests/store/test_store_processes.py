"""Several processes writing one database at once (API and workers share it)."""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import pytest

from mpctune.store import Store

N_PROCESSES = 3
N_LABELS = 20

# Run in a fresh interpreter: open the store, grade its own trajectories with its own keys
# and one trajectory with a key that every process uses, print how many it created.
_GRADER = """
import sys
from mpctune.store import open_store
url, user_id, ids, worker, n = sys.argv[1:]
ids = [int(i) for i in ids.split(",")]
store = open_store(url)
created = 0
w, n = int(worker), int(n)
work = [(f"w{w}-{i}", ids[w * n + i]) for i in range(n)] + [("shared", ids[-1])]
for key, trajectory_id in work:
    _, new = store.labels.add(
        user_id=int(user_id), trajectory_id=trajectory_id, grade=5.0, client_key=key
    )
    created += new
store.close()
print(created)
"""


# SQLite is where several writing processes need care (WAL, busy timeout, BEGIN IMMEDIATE);
# PostgreSQL is multi-process by construction, and the thread tests cover it.
@pytest.mark.parametrize("store_url", ["sqlite"], indirect=True)
def test_processes_write_concurrently_without_loss_or_duplicates(
    store: Store, store_url: str, make_trajectory: Any
) -> None:
    user, _ = store.users.create("cal", "calibrator")
    ids = store.trajectories.add_many(
        [make_trajectory(r % 12) for r in range(N_PROCESSES * N_LABELS + 1)]
    )
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                _GRADER,
                store_url,
                str(user.id),
                ",".join(map(str, ids)),
                str(w),
                str(N_LABELS),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for w in range(N_PROCESSES)
    ]
    outputs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in outputs]
    created = sum(int(out.strip()) for out, _ in outputs)
    expected = N_PROCESSES * N_LABELS + 1
    assert created == expected
    assert store.labels.count() == expected
    assert sum(store.trajectories.get(t).n_labels for t in ids) == expected
