"""Every route of the app has the intended auth requirement, and enforces it."""

from __future__ import annotations

import re
from typing import Any

from fastapi.routing import APIRoute, iter_route_contexts

from mpctune.store import Role

P = "/api/v1"
# (method, path) → the lowest role allowed; None = public. A route missing here fails.
EXPECTED: dict[tuple[str, str], str | None] = {
    ("GET", "/vendor/plotly.min.js"): None,
    ("GET", f"{P}/health"): None,
    ("GET", f"{P}/me"): "calibrator",
    ("GET", f"{P}/users"): "admin",
    ("POST", f"{P}/users"): "admin",
    ("PATCH", f"{P}/users/{{user_id}}"): "admin",
    ("POST", f"{P}/users/{{user_id}}/token"): "admin",
    ("DELETE", f"{P}/users/{{user_id}}/token"): "admin",
    ("GET", f"{P}/labelling/next"): "calibrator",
    ("GET", f"{P}/labelling/pair"): "calibrator",
    ("POST", f"{P}/labels"): "calibrator",
    ("DELETE", f"{P}/labels/{{label_id}}"): "calibrator",
    ("POST", f"{P}/labels/skip"): "calibrator",
    ("POST", f"{P}/comparisons"): "calibrator",
    ("GET", f"{P}/labels"): "calibrator",
    ("POST", f"{P}/jobs"): "engineer",
    ("GET", f"{P}/jobs"): "calibrator",
    ("GET", f"{P}/jobs/{{job_id}}"): "calibrator",
    ("POST", f"{P}/jobs/{{job_id}}/cancel"): "engineer",
    ("GET", f"{P}/workers"): "engineer",
    ("GET", f"{P}/cost-models"): "calibrator",
    ("GET", f"{P}/cost-models/{{cost_model_id}}"): "calibrator",
    ("GET", f"{P}/controllers"): "calibrator",
    ("GET", f"{P}/controllers/{{controller_set_id}}"): "calibrator",
    ("GET", f"{P}/controllers/{{controller_set_id}}.mat"): "calibrator",
    ("GET", f"{P}/controllers/{{controller_set_id}}/responses"): "calibrator",
    ("GET", f"{P}/controllers/{{controller_set_id}}/cycle"): "calibrator",
    ("GET", f"{P}/controllers/{{controller_set_id}}/validations"): "calibrator",
    ("GET", f"{P}/controllers/{{controller_set_id}}/validations/{{validation_id}}"): "calibrator",
    ("GET", f"{P}/plants"): "calibrator",
    ("GET", f"{P}/controllers/{{controller_set_id}}.dcm"): "calibrator",
    ("GET", f"{P}/labelling/trajectories/{{trajectory_id}}"): "calibrator",
    ("GET", f"{P}/rubric"): "calibrator",
    ("PUT", f"{P}/rubric"): "admin",
    ("GET", f"{P}/job-kinds"): "calibrator",
    ("POST", f"{P}/campaigns"): "engineer",
    ("GET", f"{P}/campaigns"): "calibrator",
    ("GET", f"{P}/campaigns/{{job_id}}"): "calibrator",
    ("POST", f"{P}/campaigns/{{job_id}}/cancel"): "engineer",
    ("POST", f"{P}/refinements"): "engineer",
    ("GET", f"{P}/refinements"): "calibrator",
    ("GET", f"{P}/refinements/{{job_id}}"): "calibrator",
    ("POST", f"{P}/refinements/{{job_id}}/cancel"): "engineer",
    ("GET", f"{P}/refinements/{{job_id}}/runs"): "calibrator",
    ("GET", f"{P}/refinements/{{job_id}}/runs/{{run_id}}"): "calibrator",
    ("POST", f"{P}/refinements/{{job_id}}/runs/{{run_id}}/result"): "engineer",
}
BELOW = {"engineer": "calibrator", "admin": "engineer"}


def _routes(app: Any) -> list[tuple[str, str, APIRoute]]:
    """(method, full path, route) of every API route, routers included with their prefix."""
    found = []
    for context in iter_route_contexts(app.routes):
        route = context.original_route
        if isinstance(route, APIRoute):
            found += [(m, str(context.path), route) for m in sorted(context.methods or ())]
    return found


def _declared_role(route: APIRoute) -> str | None:
    stack = list(route.dependant.dependencies)
    while stack:
        dep = stack.pop()
        role = getattr(dep.call, "required_role", None)
        if isinstance(role, Role):
            return role.value
        stack.extend(dep.dependencies)
    return None


def _target_user(api: Any) -> int:
    found = [u.id for u in api.store.users.list() if u.name == "target"]
    return found[0] if found else api.store.users.create("target", "calibrator")[0].id


def _call(api: Any, method: str, path: str, headers: dict[str, str]) -> Any:
    # User routes act on a user of their own, so revoking a token does not lock out the
    # callers of the routes checked after it.
    url = re.sub(r"\{user_id\}", str(_target_user(api)), path)
    url = re.sub(r"\{[^}]+\}", "1", url)
    body = {} if method in ("POST", "PUT", "PATCH") else None
    return api.client.request(method, url, headers=headers, json=body)


def test_every_route_is_in_the_table_with_its_declared_role(api: Any) -> None:
    routes = _routes(api.client.app)
    assert {(m, p) for m, p, _ in routes} == set(EXPECTED)
    for method, path, route in routes:
        assert _declared_role(route) == EXPECTED[(method, path)], (method, path)


def _check_route(api: Any, method: str, path: str) -> None:
    required = EXPECTED[(method, path)]
    anonymous = _call(api, method, path, {})
    if required is None:
        assert anonymous.status_code == 200
        return
    assert anonymous.status_code == 401
    assert anonymous.json()["error"] == "unauthorized"
    assert anonymous.headers["www-authenticate"] == "Bearer"
    assert _call(api, method, path, {"Authorization": "Bearer nope"}).status_code == 401
    if required in BELOW:
        denied = _call(api, method, path, api.auth(BELOW[required]))
        assert denied.status_code == 403
        assert required in denied.json()["detail"]
    allowed = _call(api, method, path, api.auth(required))
    assert allowed.status_code not in (401, 403, 500), allowed.text
    assert _call(api, method, path, api.auth("admin")).status_code not in (401, 403, 500)


def test_every_route_enforces_its_role(api: Any) -> None:
    for method, path in sorted(EXPECTED):
        try:
            _check_route(api, method, path)
        except AssertionError as exc:
            raise AssertionError(f"{method} {path}: {exc}") from exc


def _status(api: Any, token: str) -> int:
    return int(api.client.get(f"{P}/me", headers={"Authorization": f"Bearer {token}"}).status_code)


def test_revoke_rotate_disable_and_role_change_take_effect_at_once(api: Any) -> None:
    admin = api.auth("admin")
    uid, old = api.user_ids["engineer"], api.tokens["engineer"]
    assert _status(api, old) == 200  # now cached
    rotated = api.client.post(f"{P}/users/{uid}/token", headers=admin)
    assert rotated.status_code == 200
    new = rotated.json()["token"]
    assert _status(api, old) == 401 and _status(api, new) == 200  # the cache did not delay it
    demoted = api.client.patch(f"{P}/users/{uid}", json={"role": "calibrator"}, headers=admin)
    assert demoted.json()["role"] == "calibrator"
    headers = {"Authorization": f"Bearer {new}"}
    assert api.client.get(f"{P}/workers", headers=headers).status_code == 403
    off = api.client.patch(f"{P}/users/{uid}", json={"disabled": True}, headers=admin)
    assert off.status_code == 200 and off.json()["disabled"] is True
    assert _status(api, new) == 401
    listed = {u["id"]: u for u in api.client.get(f"{P}/users", headers=admin).json()}
    assert listed[uid]["disabled"] is True and listed[uid]["role"] == "calibrator"
    api.client.patch(f"{P}/users/{uid}", json={"disabled": False}, headers=admin)
    assert _status(api, new) == 200
    assert api.client.delete(f"{P}/users/{uid}/token", headers=admin).status_code == 204
    assert _status(api, new) == 401
    actions = [e.action for e in api.store.audit.list(object_kind="user", object_id=uid)]
    assert actions == ["revoke_token", "update", "update", "update", "rotate_token", "create"]


def test_a_change_made_by_another_process_shows_within_a_second(api: Any) -> None:
    import time

    token, uid = api.tokens["calibrator"], api.user_ids["calibrator"]
    assert _status(api, token) == 200  # cached by the app
    api.store.users.update(uid, disabled=True)  # as `mpctune user disable` would, directly
    deadline = time.monotonic() + 1.5
    while _status(api, token) == 200:
        assert time.monotonic() < deadline, "a disabled user still got in after 1.5 s"
        time.sleep(0.05)


def test_the_last_enabled_admin_cannot_lock_everyone_out(api: Any) -> None:
    admin = api.auth("admin")
    me = api.user_ids["admin"]
    for change in ({"disabled": True}, {"role": "engineer"}):
        refused = api.client.patch(f"{P}/users/{me}", json=change, headers=admin)
        assert refused.status_code == 409 and "last enabled admin" in refused.json()["detail"]
    strict = api.client.patch(f"{P}/users/{me}", json={"disabled": "yes"}, headers=admin)
    assert strict.status_code == 422
    missing = api.client.patch(f"{P}/users/9999", json={"disabled": True}, headers=admin)
    assert missing.status_code == 404
