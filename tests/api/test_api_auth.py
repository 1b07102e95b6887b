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


def _call(api: Any, method: str, path: str, headers: dict[str, str]) -> Any:
    url = re.sub(r"\{[^}]+\}", "1", path)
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
