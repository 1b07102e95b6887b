"""Calibrator-side API additions: settling bands in items, one trajectory as an item."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.testing import assert_allclose

from mpctune.features import EXTENDED
from mpctune.features.measures import final_value


def test_items_carry_the_feature_codes_settling_band(api: Any, make_trajectory: Any) -> None:
    api.store.trajectories.add_many([make_trajectory(0, features=np.arange(13.0))])
    item = api.client.get("/api/v1/labelling/next", headers=api.auth("calibrator")).json()
    stored = api.store.trajectories.get(item["trajectory_id"])
    bands = item["settling"]
    assert [b["output"] for b in bands] == ["y1", "y2"]
    centre = final_value(stored.y_norm, EXTENDED.params.tail_fraction)
    assert_allclose([b["centre"] for b in bands], centre, rtol=0, atol=1e-12)
    assert all(b["half_width"] == EXTENDED.params.band for b in bands)
    k = max(1, round(EXTENDED.params.tail_fraction * (stored.t.size - 1)))
    assert bands[0]["tail_start"] == float(stored.t[-k])


def test_pair_items_carry_bands(api: Any, make_trajectory: Any) -> None:
    api.store.trajectories.add_many([make_trajectory(0), make_trajectory(0)])
    pair = api.client.get("/api/v1/labelling/pair", headers=api.auth("calibrator")).json()
    assert len(pair["a"]["settling"]) == 2 and len(pair["b"]["settling"]) == 2


def test_one_trajectory_as_an_item(api: Any, make_trajectory: Any) -> None:
    [tid] = api.store.trajectories.add_many([make_trajectory(3)])
    url = f"/api/v1/labelling/trajectories/{tid}"
    item = api.client.get(url, headers=api.auth("calibrator")).json()
    assert item["trajectory_id"] == tid and item["region"] == 3 and item["probe"] is False
    assert len(item["settling"]) == 2
    missing = api.client.get(
        "/api/v1/labelling/trajectories/999999", headers=api.auth("calibrator")
    )
    assert missing.status_code == 404
    assert api.client.get(url).status_code == 401


def test_rubric_default_then_admin_edit(api: Any) -> None:
    got = api.client.get("/api/v1/rubric", headers=api.auth("calibrator"))
    assert got.status_code == 200
    rubric = got.json()
    assert sorted(rubric["boost"], key=float) == ["0", "3", "5", "7", "10"]
    assert sorted(rubric["egr"], key=float) == ["0", "3", "5", "7", "10"]
    rubric["boost"]["5"] = "Overshoot 5-10 %, settled in 2 s."
    denied = api.client.put("/api/v1/rubric", json=rubric, headers=api.auth("engineer"))
    assert denied.status_code == 403
    saved = api.client.put("/api/v1/rubric", json=rubric, headers=api.auth("admin"))
    assert saved.status_code == 200 and saved.json()["updated_by"] == "admin"
    again = api.client.get("/api/v1/rubric", headers=api.auth("calibrator")).json()
    assert again["boost"]["5"] == "Overshoot 5-10 %, settled in 2 s."
    del rubric["egr"]["7"]
    bad = api.client.put("/api/v1/rubric", json=rubric, headers=api.auth("admin"))
    assert bad.status_code == 422 and "egr" in bad.text
    stored = api.store.app_values.get("rubric")
    assert stored is not None and stored.updated_by == api.user_ids["admin"]


def test_comparison_verdicts_are_stored_per_output(api: Any, make_trajectory: Any) -> None:
    a, b = api.store.trajectories.add_many([make_trajectory(0), make_trajectory(0)])
    body = {"a_id": a, "b_id": b, "outcome": "a", "client_key": "v1"}
    with_verdicts = {**body, "verdicts": {"boost": "a", "egr": "b"}}
    first = api.client.post(
        "/api/v1/comparisons", json=with_verdicts, headers=api.auth("calibrator")
    )
    assert first.status_code == 201 and first.json()["verdicts"] == {"boost": "a", "egr": "b"}
    [stored] = api.store.comparisons.list(user_id=api.user_ids["calibrator"])
    assert stored.verdicts == {"boost": "a", "egr": "b"} and stored.outcome.value == "a"
    plain = api.client.post(
        "/api/v1/comparisons", json={**body, "client_key": "v2"}, headers=api.auth("calibrator")
    )
    assert plain.status_code == 201 and plain.json()["verdicts"] is None
    for bad in ({"boost": "left"}, {"overall": "a"}):
        wrong = {**body, "client_key": "v3", "verdicts": bad}
        got = api.client.post("/api/v1/comparisons", json=wrong, headers=api.auth("calibrator"))
        assert got.status_code == 422, bad


def test_workers_say_warming_up_ready_or_offline(api: Any) -> None:
    from datetime import timedelta

    from sqlalchemy import update

    from mpctune.store.models import Worker, utcnow

    api.store.workers.beat("h-w0", hostname="h", pid=1)
    api.store.workers.mark_ready("h-w1", hostname="h", pid=2)
    api.store.workers.mark_ready("h-w2", hostname="h", pid=3)
    with api.store.session() as s:
        s.execute(
            update(Worker)
            .where(Worker.executor_id == "h-w2")
            .values(last_seen=utcnow() - timedelta(hours=1))
        )
    listed = api.client.get("/api/v1/workers", headers=api.auth("engineer")).json()
    assert {w["executor_id"]: w["state"] for w in listed} == {
        "h-w0": "warming up",
        "h-w1": "ready",
        "h-w2": "offline",
    }


def test_exclude_ids_beyond_a_database_integer_are_refused(api: Any) -> None:
    url = "/api/v1/labelling/next?exclude=1,551936867949"
    got = api.client.get(url, headers=api.auth("calibrator"))
    assert got.status_code == 422 and "at most" in got.text
