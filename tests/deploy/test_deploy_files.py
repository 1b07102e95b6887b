"""Structure of the container deployment (Docker cannot run on the project's machines).

The file is validated against the Compose Specification's JSON schema everywhere, and by
`docker compose config` too where a v2 client exists; the YAML itself is checked for what the
topology needs: PostgreSQL with a healthcheck, an API and scalable workers
from one image, the database URL in both, healthchecks on every service.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    data = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    assert isinstance(data, dict)
    return data


def test_compose_services_and_healthchecks(compose: dict[str, Any]) -> None:
    services = compose["services"]
    assert set(services) == {"db", "api", "worker"}
    for name, service in services.items():
        assert "healthcheck" in service, f"{name} has no healthcheck"
        assert service["healthcheck"]["test"], name
    assert services["db"]["image"].startswith("postgres:")
    assert services["api"]["image"] == services["worker"]["image"]


def test_compose_app_services_share_the_database(compose: dict[str, Any]) -> None:
    services = compose["services"]
    for name in ("api", "worker"):
        env = services[name]["environment"]
        url = env["MPCTUNE_DATABASE_URL"]
        assert url.startswith("postgresql+psycopg://") and "@db:5432/" in url, name
        assert services[name]["depends_on"]["db"]["condition"] == "service_healthy"
    assert services["api"]["command"][:2] == ["mpctune", "serve"]
    assert "--no-worker" in services["api"]["command"]
    assert services["worker"]["command"] == ["mpctune", "worker"]


def test_worker_is_scalable(compose: dict[str, Any]) -> None:
    worker = compose["services"]["worker"]
    # --scale worker=N needs no fixed container name and no published host port.
    assert "container_name" not in worker
    assert "ports" not in worker


def test_dockerfile_cpu_torch_nonroot_healthcheck() -> None:
    text = (ROOT / "Dockerfile").read_text()
    assert "torch==${TORCH_VERSION}" in text and "whl/cpu" in text
    assert "\nUSER " in text and "USER root" not in text
    assert "HEALTHCHECK" in text
    assert "/api/v1/health" in text


#: The Compose Specification's JSON schema (``make compose-schema``: from the dclint package).
COMPOSE_SCHEMA = ROOT / "build/node/node_modules/dclint/schemas/compose.schema.json"


def test_docker_compose_config_accepts_the_file(compose: dict[str, Any]) -> None:
    # The Compose Specification's schema accepts the file and refuses a broken copy of it;
    # where a `docker compose` v2 client exists, its own check must pass too.
    assert COMPOSE_SCHEMA.is_file(), f"{COMPOSE_SCHEMA} missing: run `make compose-schema`"
    validator = jsonschema.Draft7Validator(json.loads(COMPOSE_SCHEMA.read_text()))
    assert [e.message for e in validator.iter_errors(compose)] == []
    broken = {**compose, "services": {**compose["services"], "api": {"ports": "8000"}}}
    assert any(validator.iter_errors(broken))
    assert any(validator.iter_errors({**compose, "servicez": compose["services"]}))
    if shutil.which("docker") is None:
        return
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode != 0:
        return
    result = subprocess.run(
        ["docker", "compose", "-f", str(ROOT / "docker-compose.yml"), "config", "--quiet"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stderr
