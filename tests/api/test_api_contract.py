"""The API's contract at its edges: malformed bodies, body limits, OPTIONS, strict types,
and constraints the OpenAPI schema states."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

P = "/api/v1"


def _post(api: Any, path: str, content: bytes | Iterator[bytes]) -> Any:
    headers = {**api.auth("calibrator"), "Content-Type": "application/json"}
    return api.client.post(f"{P}{path}", content=content, headers=headers)


def test_malformed_bodies_are_a_422_naming_the_body(api: Any) -> None:
    for content in (b'{"grade": "\xff"}', b'{"grade": ', b"\x00\x01"):
        r = _post(api, "/labels", content)
        assert r.status_code == 422, (content, r.text)
        assert r.json()["error"] == "invalid_input"
        assert r.json()["fields"][0]["field"] == "body"


def test_a_chunked_body_over_the_limit_is_a_413(api: Any) -> None:
    limit = api.client.app.state.settings.max_body_bytes

    def chunks() -> Iterator[bytes]:
        yield b'{"client_key": "'
        for _ in range(limit // 65536 + 2):
            yield b"x" * 65536
        yield b'"}'

    r = _post(api, "/labels", chunks())
    assert r.status_code == 413 and r.json()["error"] == "payload_too_large"
    assert api.store.labels.count() == 0


def test_options_lists_the_allowed_methods_of_an_api_path(api: Any) -> None:
    jobs = api.client.options(f"{P}/jobs")
    assert jobs.status_code == 204 and jobs.headers["allow"] == "GET, OPTIONS, POST"
    label = api.client.options(f"{P}/labels/12")
    assert label.status_code == 204 and label.headers["allow"] == "DELETE, OPTIONS"
    assert api.client.options(f"{P}/no-such-thing").status_code == 404


def test_types_are_strict(api: Any, make_trajectory: Any) -> None:
    [tid] = api.store.trajectories.add_many([make_trajectory()])
    headers = api.auth("calibrator")
    for body in (
        {"trajectory_id": tid, "grade": True, "client_key": "k"},
        {"trajectory_id": str(tid), "grade": 5.0, "client_key": "k"},
        {"trajectory_id": tid, "grade": "5", "client_key": "k"},
    ):
        r = api.client.post(f"{P}/labels", json=body, headers=headers)
        assert r.status_code == 422, body
    ok = api.client.post(
        f"{P}/labels", json={"trajectory_id": tid, "grade": 5, "client_key": "k"}, headers=headers
    )
    assert ok.status_code == 201 and ok.json()["grade"] == 5.0  # an integer grade is a number


def test_the_schema_states_exclude_distinct_pairs_and_the_validate_set(api: Any) -> None:
    import re

    spec = api.client.get("/openapi.json").json()
    params = {p["name"]: p for p in spec["paths"][f"{P}/labelling/next"]["get"]["parameters"]}
    pattern = params["exclude"]["schema"]["anyOf"][0]["pattern"]
    assert re.match(pattern, "1,2, 30") and re.match(pattern, "")
    assert not re.match(pattern, "1;2") and not re.match(pattern, ",".join(["1"] * 101))
    schemas = spec["components"]["schemas"]
    assert schemas["ComparisonIn"]["x-constraints"] == ["a_id != b_id"]
    job = schemas["JobIn"]
    assert job["if"]["properties"]["kind"]["const"] == "validate"
    assert job["then"]["properties"]["params"]["required"] == ["controller_set_id"]
    same = api.client.post(
        f"{P}/comparisons",
        json={"a_id": 3, "b_id": 3, "outcome": "a", "client_key": "c"},
        headers=api.auth("calibrator"),
    )
    assert same.status_code == 422 and "b_id" in same.json()["detail"]
    missing = api.client.post(
        f"{P}/jobs", json={"kind": "validate", "params": {}}, headers=api.auth("engineer")
    )
    assert missing.status_code == 422 and "controller_set_id" in missing.json()["detail"]
