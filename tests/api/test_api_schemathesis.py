"""Property-based run over the OpenAPI schema: no 5xx, every response conforms to the schema.

Schemathesis generates up to :data:`MAX_EXAMPLES` requests per operation with an admin's token
and :data:`MAX_EXAMPLES_OTHER` with a calibrator's and with an engineer's (a store with
trajectories, a label, a job and a controller set so that ids often exist), on SQLite and on
PostgreSQL, and checks each response: not a server error, a documented status
code and content type, a body matching the documented schema. (Its pytest plugin does not
load under this pytest, so the operations are driven through ``as_strategy`` and Hypothesis
directly.)
"""

from __future__ import annotations

from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.core.result import Ok
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

MAX_EXAMPLES = 30
#: Calibrators and engineers meet 403 on most routes early: fewer examples find as much.
MAX_EXAMPLES_OTHER = 8
CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]


def _seed(api: Any, make_trajectory: Any) -> None:
    store = api.store
    ids = store.trajectories.add_many([make_trajectory(r % 12) for r in range(6)])
    store.labels.add(
        user_id=api.user_ids["admin"], trajectory_id=ids[0], grade=6.0, client_key="seed"
    )
    store.jobs.create("train", {"seed": 0}, api.user_ids["engineer"])
    eye = [[[float(i == j) for j in range(n)] for i in range(n)] for n in (4, 3)]
    store.controller_sets.add(
        regions=[
            {"region": r, "theta": [1500.0, 40.0], "P": eye[0], "Q": eye[0], "R": eye[1]}
            for r in range(12)
        ],
        provenance={"plant": "airpath4", "seed": 0, "preset": "default"},
    )


def _fuzz(operation: Any, headers: dict[str, str], max_examples: int) -> None:
    @given(case=operation.as_strategy())
    @settings(
        max_examples=max_examples,
        deadline=None,
        derandomize=True,
        database=None,
        phases=[Phase.explicit, Phase.generate],  # report failures as found, no shrinking
        suppress_health_check=list(HealthCheck),
    )
    def run(case: Any) -> None:
        case.call_and_validate(headers=headers, checks=CHECKS)

    run()


@pytest.mark.parametrize(
    ("role", "max_examples"),
    [("admin", MAX_EXAMPLES), ("engineer", MAX_EXAMPLES_OTHER), ("calibrator", MAX_EXAMPLES_OTHER)],
)
def test_api_conforms_to_its_schema(
    api: Any, make_trajectory: Any, role: str, max_examples: int
) -> None:
    _seed(api, make_trajectory)
    schema = schemathesis.openapi.from_asgi("/openapi.json", api.client.app)
    failures: list[str] = []
    tested = 0
    for result in schema.get_all_operations():
        assert isinstance(result, Ok), result
        operation = result.ok()
        tested += 1
        try:
            _fuzz(operation, api.auth(role), max_examples)
        except Exception as exc:  # collect every operation's failure, then report all
            failures.append(f"{operation.method.upper()} {operation.path}: {exc}")
    assert tested >= 20
    if role == "admin":  # valid submissions were really queued (own DBOS database)
        assert len(api.store.jobs.list()) > 1
    assert not failures, "\n\n".join(failures)
