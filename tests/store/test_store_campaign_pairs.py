"""The Compare page offers a running campaign's compare items first, each against the
response it was proposed to beat (on both databases)."""

from __future__ import annotations

from typing import Any

from mpctune import labelling
from mpctune.store import JobStatus, Store
from mpctune.store import labelling as queries
from mpctune.store.campaigns import pending_pairs, save_state


def _campaign(store: Store, items: list[dict[str, Any]]) -> int:
    job = store.jobs.create("campaign", {}, None)
    store.jobs.update(job.id, status=JobStatus.RUNNING)
    save_state(store, job.id, {"rounds": [{"round": 1, "phase": "waiting", "items": items}]})
    return job.id


def test_campaign_compare_items_come_first_against_their_champion(
    store: Store, make_trajectory: Any
) -> None:
    ids = store.trajectories.add_many([make_trajectory(3, key=f"t{i}") for i in range(5)])
    champion, item, graded_item = ids[4], ids[2], ids[1]
    items = [
        {"trajectory_id": graded_item, "kind": "grade", "region": 3, "against": None},
        {"trajectory_id": item, "kind": "compare", "region": 3, "against": champion},
    ]
    job_id = _campaign(store, items)
    ann, _ = store.users.create("ann", "calibrator")
    bob, _ = store.users.create("bob", "calibrator")
    assert pending_pairs(store) == [(item, champion, 3)]
    a, b = labelling.next_pair(store, user_id=ann.id)  # type: ignore[misc]
    assert (a.id, b.id) == (item, champion)
    assert labelling.next_pair(store, user_id=ann.id, region=5) is None  # another region
    other = labelling.next_pair(store, user_id=ann.id, exclude=[champion])
    assert other is not None and champion not in (other[0].id, other[1].id)
    store.comparisons.add(user_id=ann.id, a_id=item, b_id=champion, outcome="a", client_key="k")
    # Answered (by anyone): no longer pending, and the Compare page goes on as before.
    assert pending_pairs(store) == []
    after = labelling.next_pair(store, user_id=bob.id)
    plain = queries.next_pair(store, user_id=bob.id)
    assert after is not None and plain is not None
    assert (after[0].id, after[1].id) == (plain[0].id, plain[1].id)
    store.jobs.update(job_id, status=JobStatus.SUCCEEDED)
    assert pending_pairs(store) == []  # only running campaigns count
