"""The ``/api/v1`` routers, one per domain; every route declares its role dependency."""

from __future__ import annotations

from typing import Any

from mpctune.api.schemas import ErrorBody

ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    status: {"model": ErrorBody, "description": text}
    for status, text in (
        (401, "Missing or invalid bearer token"),
        (403, "The caller's role does not allow this"),
        (404, "Not found"),
        (409, "Conflicts with stored state"),
        (413, "Request body too large"),
        (422, "Invalid input: `detail` and `fields` say which field and why"),
        (503, "Database or job engine unavailable"),
    )
}
