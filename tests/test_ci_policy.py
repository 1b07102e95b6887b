"""CI fails, not skips: tests/conftest.py's rule for missing services, run on small test files.

Each case runs pytest in a subprocess on a copy of tests/conftest.py (its Chromium path
pointed at a file that does not exist) with and without ``CI=true``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

_CONFTEST = Path(__file__).resolve().parent / "conftest.py"

_CASES = {
    "test_node.py": """
import pytest
NODE = None
pytestmark = pytest.mark.skipif(NODE is None, reason="node is not installed")
def test_module_needing_node():
    pass
""",
    "test_chromium.py": """
import pytest
@pytest.fixture
def browser():
    pytest.skip("chromium is missing")
def test_page(browser):
    pass
""",
    "test_postgres.py": """
import pytest
@pytest.fixture
def postgres_url(require_service):
    require_service("PostgreSQL is not reachable at postgresql://nowhere")
def test_store(postgres_url):
    pass
def test_needs_nothing():
    pass
""",
}


def _run(tmp_path: Path, ci: str | None) -> subprocess.CompletedProcess[str]:
    conftest = _CONFTEST.read_text(encoding="utf-8")
    missing = tmp_path / "no-such-chromium"
    assert 'CHROMIUM = Path("/usr/bin/chromium")' in conftest
    conftest = conftest.replace('Path("/usr/bin/chromium")', f"Path({str(missing)!r})")
    (tmp_path / "conftest.py").write_text(conftest, encoding="utf-8")
    for name, text in _CASES.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-rfEs", "-q", str(tmp_path)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_missing_services_fail_under_ci(tmp_path: Path) -> None:
    done = _run(tmp_path, "true")
    out = done.stdout
    assert done.returncode == 1, out
    assert "1 passed, 3 errors" in out, out  # failed in setup: reported as errors
    assert "CI=true and node is not installed" in out
    assert "CI=true and " + str(tmp_path / "no-such-chromium") + " is missing" in out
    assert "CI=true and PostgreSQL is not reachable" in out


@pytest.mark.parametrize("ci", [None, "false"])
def test_missing_services_skip_with_a_message_elsewhere(tmp_path: Path, ci: str | None) -> None:
    done = _run(tmp_path, ci)
    out = done.stdout
    assert done.returncode == 0, out
    assert "1 passed, 3 skipped" in out, out
    assert "node is not installed" in out and "PostgreSQL is not reachable" in out
