"""Labelling over HTTP: next item, idempotent grades, undo, skip, probes, pairs, export."""

from __future__ import annotations

import csv
import io
from typing import Any

import numpy as np
from numpy.testing import assert_allclose

from mpctune import labelling


def _seed(api: Any, make_trajectory: Any, n: int = 24) -> list[int]:
    ids: list[int] = api.store.trajectories.add_many([make_trajectory(i % 12) for i in range(n)])
    return ids


def _grade(api: Any, tid: int, grade: float, key: str, role: str = "calibrator") -> Any:
    body = {"trajectory_id": tid, "grade": grade, "client_key": key, "time_taken_ms": 2100}
    return api.client.post("/api/v1/labels", json=body, headers=api.auth(role))


def test_next_item_has_series_features_and_progress(api: Any, make_trajectory: Any) -> None:
    _seed(api, make_trajectory)
    response = api.client.get("/api/v1/labelling/next", headers=api.auth("calibrator"))
    assert response.status_code == 200
    item = response.json()
    stored = api.store.trajectories.get(item["trajectory_id"])
    assert_allclose(item["series"]["y1"], stored.y_norm[:, 0], rtol=0, atol=0)
    assert_allclose(item["series"]["y2_phys"], stored.y_phys[:, 1], rtol=0, atol=0)
    assert item["series"]["r_phys"] == stored.reference.tolist()
    assert item["series"]["u"] is None
    assert item["features"]["names"][0] == "f0"  # 10 values do not match a known feature set
    assert len(item["features"]["values"]) == 10
    assert item["progress"] == {"graded_by_me": 0, "graded_total": 0, "needed_for_model": 10}
    assert item["probe"] is False


def test_known_feature_set_gets_names_and_units(api: Any, make_trajectory: Any) -> None:
    api.store.trajectories.add_many([make_trajectory(0, features=np.arange(13.0))])
    item = api.client.get("/api/v1/labelling/next", headers=api.auth("calibrator")).json()
    assert item["features"]["names"][:2] == ["y1_undershoot", "y1_overshoot"]
    assert item["features"]["units"][2] == "s"


def test_cold_start_spreads_over_regions(api: Any, make_trajectory: Any) -> None:
    _seed(api, make_trajectory)
    regions = []
    for i in range(labelling.PROBE_EVERY):  # before the first repeated probe
        item = api.client.get("/api/v1/labelling/next", headers=api.auth("calibrator")).json()
        regions.append(item["region"])
        assert _grade(api, item["trajectory_id"], 5.0, f"k{i}").status_code == 201
    assert regions == list(range(labelling.PROBE_EVERY))


def test_grade_is_idempotent_by_client_key(api: Any, make_trajectory: Any) -> None:
    [tid, *_] = _seed(api, make_trajectory)
    first = _grade(api, tid, 7.0, "key-1")
    again = _grade(api, tid, 7.0, "key-1")
    assert (first.status_code, again.status_code) == (201, 200)
    assert first.json() == again.json()
    assert first.json()["time_taken_ms"] == 2100 and first.json()["kind"] == "human"
    conflict = _grade(api, tid, 3.0, "key-1")
    assert conflict.status_code == 409 and conflict.json()["error"] == "conflict"
    # another user may reuse the same key
    assert _grade(api, tid, 3.0, "key-1", role="calibrator2").status_code == 201
    assert api.store.labels.count() == 2


def test_invalid_grade_names_the_field(api: Any, make_trajectory: Any) -> None:
    [tid, *_] = _seed(api, make_trajectory)
    response = _grade(api, tid, 10.5, "k")
    assert response.status_code == 422
    body = response.json()
    assert body["error"] == "invalid_input"
    assert body["fields"][0]["field"] == "grade" and "grade" in body["detail"]
    missing = api.client.post(
        "/api/v1/labels", json={"grade": 5}, headers=api.auth("calibrator")
    ).json()
    assert {f["field"] for f in missing["fields"]} == {"trajectory_id", "client_key"}
    unknown = _grade(api, 9999, 5.0, "k")
    assert unknown.status_code == 404 and "trajectory" in unknown.json()["detail"]
    garbage = api.client.post(
        "/api/v1/labels", content=b"{not json", headers=api.auth("calibrator")
    )
    assert garbage.status_code == 422 and garbage.json()["error"] == "invalid_input"
    # PostgreSQL text cannot hold NUL: such a key is the client's error, not a 503.
    for key in ("a\x00b", "line\nbreak"):
        control = _grade(api, tid, 5.0, key)
        assert control.status_code == 422, control.text
        assert control.json()["fields"][0]["field"] == "client_key"
    assert api.store.labels.list() == []


def test_undo_and_skip(api: Any, make_trajectory: Any) -> None:
    ids = _seed(api, make_trajectory, n=2)
    label = _grade(api, ids[0], 4.0, "u1").json()
    other = api.client.delete(f"/api/v1/labels/{label['id']}", headers=api.auth("calibrator2"))
    assert other.status_code == 403
    undo = api.client.delete(f"/api/v1/labels/{label['id']}", headers=api.auth("calibrator"))
    assert undo.status_code == 204 and api.store.labels.count() == 0
    skip = api.client.post(
        "/api/v1/labels/skip", json={"trajectory_id": ids[0]}, headers=api.auth("calibrator")
    )
    assert skip.status_code == 204
    item = api.client.get("/api/v1/labelling/next", headers=api.auth("calibrator")).json()
    assert item["trajectory_id"] == ids[1]
    _grade(api, ids[1], 6.0, "u2")
    done = api.client.get("/api/v1/labelling/next", headers=api.auth("calibrator"))
    assert done.status_code == 204 and done.content == b""


def test_exclude_and_region_filters(api: Any, make_trajectory: Any) -> None:
    ids = _seed(api, make_trajectory)
    headers = api.auth("calibrator")
    first = api.client.get("/api/v1/labelling/next", headers=headers).json()["trajectory_id"]
    second = api.client.get(
        "/api/v1/labelling/next", params={"exclude": str(first)}, headers=headers
    ).json()
    assert second["trajectory_id"] != first
    in_region = api.client.get("/api/v1/labelling/next", params={"region": 7}, headers=headers)
    assert in_region.json()["region"] == 7
    bad = api.client.get("/api/v1/labelling/next", params={"region": 12}, headers=headers)
    assert bad.status_code == 422 and bad.json()["fields"][0]["field"] == "query.region"
    assert len(ids) == 24


def test_repeated_probe_after_every_ten_grades(api: Any, make_trajectory: Any) -> None:
    _seed(api, make_trajectory, n=30)
    headers = api.auth("calibrator")
    graded = []
    for i in range(labelling.PROBE_EVERY):
        item = api.client.get("/api/v1/labelling/next", headers=headers).json()
        assert item["probe"] is False
        graded.append(item["trajectory_id"])
        _grade(api, item["trajectory_id"], 5.0, f"p{i}")
    probe = api.client.get("/api/v1/labelling/next", headers=headers).json()
    assert probe["probe"] is True and probe["trajectory_id"] == graded[0]
    assert _grade(api, probe["trajectory_id"], 5.5, "probe").status_code == 201
    after = api.client.get("/api/v1/labelling/next", headers=headers).json()
    assert after["probe"] is False and after["trajectory_id"] not in graded


def test_a_second_grade_of_one_response_is_409_unless_a_probe(
    api: Any, make_trajectory: Any
) -> None:
    ids = _seed(api, make_trajectory, n=2)
    assert _grade(api, ids[0], 5.0, "first").status_code == 201
    assert _grade(api, ids[0], 5.0, "first").status_code == 200  # a retry of the same key
    again = _grade(api, ids[0], 6.0, "second")
    assert again.status_code == 409 and "graded by you already" in again.json()["detail"]
    assert _grade(api, ids[0], 6.0, "other", role="calibrator2").status_code == 201
    assert [x.client_key for x in api.store.labels.list(trajectory_id=ids[0])] == [
        "first",
        "other",
    ]


def test_sessions_of_one_calibrator_are_handed_different_items(
    api: Any, make_trajectory: Any
) -> None:
    _seed(api, make_trajectory, n=3)
    headers = api.auth("calibrator")
    seen = [api.client.get("/api/v1/labelling/next", headers=headers).json() for _ in range(3)]
    assert len({x["trajectory_id"] for x in seen}) == 3  # each leased to the session asking
    assert api.client.get("/api/v1/labelling/next", headers=headers).status_code == 204
    other = api.client.get("/api/v1/labelling/next", headers=api.auth("calibrator2")).json()
    assert other["trajectory_id"] == seen[0]["trajectory_id"]  # leases are per person


def test_a_named_session_is_handed_back_what_it_holds(api: Any, make_trajectory: Any) -> None:
    _seed(api, make_trajectory, n=2)
    headers = api.auth("calibrator")

    def next_id(session: str) -> int:
        r = api.client.get("/api/v1/labelling/next", params={"session": session}, headers=headers)
        assert r.status_code == 200, r.text
        return int(r.json()["trajectory_id"])

    tab_a = next_id("tab-a")
    assert next_id("tab-a") == tab_a  # a reloaded tab: what it held
    assert next_id("tab-b") != tab_a  # another tab of the same calibrator: something else
    bad = api.client.get("/api/v1/labelling/next", params={"session": "a b"}, headers=headers)
    assert bad.status_code == 422


def test_pairs_and_comparisons(api: Any, make_trajectory: Any) -> None:
    _seed(api, make_trajectory)
    headers = api.auth("calibrator")
    pair = api.client.get("/api/v1/labelling/pair", headers=headers).json()
    a, b = pair["a"], pair["b"]
    assert a["region"] == b["region"] and a["trajectory_id"] != b["trajectory_id"]
    body = {"a_id": a["trajectory_id"], "b_id": b["trajectory_id"], "outcome": "a"}
    first = api.client.post(
        "/api/v1/comparisons", json={**body, "client_key": "c"}, headers=headers
    )
    again = api.client.post(
        "/api/v1/comparisons", json={**body, "client_key": "c"}, headers=headers
    )
    assert (first.status_code, again.status_code) == (201, 200)
    assert first.json()["outcome"] == "a"
    bad = api.client.post(
        "/api/v1/comparisons", json={**body, "outcome": "maybe", "client_key": "d"}, headers=headers
    )
    assert bad.status_code == 422 and bad.json()["fields"][0]["field"] == "outcome"
    # the compared pair is not offered again in that order
    nxt = api.client.get("/api/v1/labelling/pair", headers=headers).json()
    assert {nxt["a"]["trajectory_id"], nxt["b"]["trajectory_id"]} != {
        a["trajectory_id"],
        b["trajectory_id"],
    }


def test_export_json_and_csv_with_visibility(api: Any, make_trajectory: Any) -> None:
    ids = _seed(api, make_trajectory, n=3)
    _grade(api, ids[0], 2.5, "a")
    _grade(api, ids[1], 8.0, "b", role="calibrator2")
    mine = api.client.get("/api/v1/labels", headers=api.auth("calibrator")).json()
    assert [lab["grade"] for lab in mine] == [2.5]
    forbidden = api.client.get(
        "/api/v1/labels",
        params={"user_id": api.user_ids["calibrator2"]},
        headers=api.auth("calibrator"),
    )
    assert forbidden.status_code == 403
    everyone = api.client.get("/api/v1/labels", headers=api.auth("engineer")).json()
    assert len(everyone) == 2
    exported = api.client.get(
        "/api/v1/labels", params={"format": "csv"}, headers=api.auth("engineer")
    )
    assert exported.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(exported.text)))
    assert [float(r["grade"]) for r in rows] == [2.5, 8.0]
    assert rows[0]["time_taken_ms"] == "2100"


def test_errors_are_json_and_bodies_are_limited(api: Any) -> None:
    missing = api.client.get("/api/v1/nowhere", headers=api.auth("calibrator"))
    assert missing.status_code == 404 and missing.json()["error"] == "not_found"
    big = api.client.post(
        "/api/v1/labels", content=b"x" * 2_000_000, headers=api.auth("calibrator")
    )
    assert big.status_code == 413 and big.json()["error"] == "payload_too_large"
    job = api.client.get("/api/v1/jobs/12345", headers=api.auth("calibrator"))
    assert job.status_code == 404 and "12345" in job.json()["detail"]


def test_pair_excludes_the_pair_on_screen(api: Any, make_trajectory: Any) -> None:
    ids = _seed(api, make_trajectory, n=36)  # 3 per region
    headers = api.auth("calibrator")
    shown = api.client.get("/api/v1/labelling/pair", headers=headers).json()
    on_screen = {shown["a"]["trajectory_id"], shown["b"]["trajectory_id"]}
    ahead = api.client.get(
        "/api/v1/labelling/pair",
        params={"exclude": ",".join(str(i) for i in sorted(on_screen))},
        headers=headers,
    ).json()
    assert not {ahead["a"]["trajectory_id"], ahead["b"]["trajectory_id"]} & on_screen
    assert ahead["a"]["region"] == ahead["b"]["region"]
    # Excluding everything leaves nothing; malformed lists are a 422 naming the field.
    everything = ",".join(str(i) for i in ids)
    empty = api.client.get(
        "/api/v1/labelling/pair", params={"exclude": everything}, headers=headers
    )
    assert empty.status_code == 204
    bad = api.client.get("/api/v1/labelling/pair", params={"exclude": "1,x"}, headers=headers)
    assert bad.status_code == 422 and "exclude" in bad.json()["detail"]


def test_concurrent_undo_over_http_is_one_204_and_the_rest_404(
    api: Any, make_trajectory: Any
) -> None:
    from concurrent.futures import ThreadPoolExecutor

    ids = _seed(api, make_trajectory, n=1)
    _grade(api, ids[0], 3.0, "stay", role="calibrator2")
    label = _grade(api, ids[0], 4.0, "go").json()
    url = f"/api/v1/labels/{label['id']}"
    with ThreadPoolExecutor(max_workers=6) as pool:
        codes = list(
            pool.map(lambda _: api.client.delete(url, headers=api.auth("calibrator")).status_code,
                     range(12))
        )  # fmt: skip
    assert sorted(codes) == [204] + [404] * 11
    assert api.store.trajectories.get(ids[0]).n_labels == 1
    assert api.store.labels.count() == 1


def test_csv_export_neutralises_formula_cells(api: Any, make_trajectory: Any) -> None:
    keys = ['=HYPERLINK("x")', "+1", "-2", "@SUM(A1)", "plain-key"]
    ids = _seed(api, make_trajectory, n=len(keys))
    for i, key in enumerate(keys):
        assert _grade(api, ids[i], float(i), key).status_code == 201
    exported = api.client.get(
        "/api/v1/labels", params={"format": "csv"}, headers=api.auth("engineer")
    )
    cells = [r["client_key"] for r in csv.DictReader(io.StringIO(exported.text))]
    assert cells == ['\'=HYPERLINK("x")', "'+1", "'-2", "'@SUM(A1)", "plain-key"]
    as_json = api.client.get("/api/v1/labels", headers=api.auth("engineer")).json()
    assert [lab["client_key"] for lab in as_json] == keys  # JSON keeps them verbatim


def test_neutralise_cell_covers_tab_and_carriage_return() -> None:
    from mpctune.api.routers.labelling import neutralise_cell

    assert neutralise_cell("\tcmd") == "'\tcmd" and neutralise_cell("\r=1") == "'\r=1"
    assert neutralise_cell("") == "" and neutralise_cell("a=b") == "a=b"


def _drop_connections(api: Any, drops: Any) -> None:
    """Cut the app's database connections: pg_terminate_backend on PostgreSQL, the SQLite
    emulation (mpctune.store.faults) otherwise."""
    if drops is not None:
        drops.drop()
        return
    import psycopg

    url = api.store.database.engine.url.render_as_string(hide_password=False)
    with psycopg.connect(url.replace("+psycopg", ""), autocommit=True) as conn:
        conn.execute(
            "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
            "WHERE datname = current_database() AND pid <> pg_backend_pid()"
        )


def test_grading_through_dropped_connections_stores_each_grade_once(
    api: Any, make_trajectory: Any
) -> None:
    from mpctune.store.faults import ConnectionDrops

    ids = _seed(api, make_trajectory, n=12)
    sqlite = api.store.kind == "sqlite"
    drops = ConnectionDrops(api.store.database.engine) if sqlite else None
    accepted, failures = [], 0
    for i, tid in enumerate(ids):
        _drop_connections(api, drops)  # before every grade: a stale pool each time
        for _attempt in range(5):  # the client retries with the same key, as the app does
            r = _grade(api, tid, float(i % 10), f"drop-{i}")
            if r.status_code in (200, 201):
                accepted.append(r.json()["id"])
                break
            assert r.status_code == 503, r.text  # a dropped connection is never a 500
            failures += 1
    if drops is not None:
        drops.remove()
    assert len(accepted) == len(ids)  # every grade got through
    stored = api.store.labels.list()
    assert sorted(x.id for x in stored) == sorted(accepted)  # each exactly once
    assert sorted(x.client_key for x in stored) == sorted(f"drop-{i}" for i in range(12))
    assert sum(api.store.trajectories.get(t).n_labels for t in ids) == 12
    assert failures <= len(ids)  # pre-ping and retries absorb most drops
