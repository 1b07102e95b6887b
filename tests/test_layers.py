"""The import contracts (pyproject's [tool.importlinter]) hold, match docs/interfaces.md, and
catch a violation."""

from __future__ import annotations

import itertools
import os
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")


def _contracts() -> list[dict[str, object]]:
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    contracts: list[dict[str, object]] = config["tool"]["importlinter"]["contracts"]
    return contracts


def _lint(cwd: Path, pythonpath: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-cache"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_the_contracts_are_kept() -> None:
    done = _lint(REPO)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "0 broken" in done.stdout


def test_the_layers_are_the_documented_direction() -> None:
    docs = (REPO / "docs" / "interfaces.md").read_text(encoding="utf-8")
    match = re.search(r"^plant → .*$", docs, flags=re.MULTILINE)
    assert match, "docs/interfaces.md states the dependency direction"
    documented = [
        [name.strip() for name in step.split("/")] for step in match.group(0).rstrip(".").split("→")
    ]
    (layers,) = [c["layers"] for c in _contracts() if c["type"] == "layers"]
    assert isinstance(layers, list)
    bottom_up = [
        [name.strip().removeprefix("mpctune.") for name in layer.split("|")]
        for layer in reversed(layers)
    ]
    height = {name: i for i, layer in enumerate(bottom_up) for name in layer}
    for lower, upper in itertools.pairwise(documented):
        assert max(height[n] for n in lower) < min(height[n] for n in upper), (lower, upper)
    expert, costmodel = height["expert"], height["costmodel"]
    assert expert == costmodel  # siblings, as documented ("expert / costmodel")


def test_an_upward_import_breaks_the_contract(tmp_path: Path) -> None:
    source = tmp_path / "src"
    shutil.copytree(
        REPO / "backend" / "mpctune",
        source / "mpctune",
        ignore=shutil.ignore_patterns("__pycache__"),
    )
    nominal = source / "mpctune" / "plant" / "nominal.py"
    nominal.write_text(
        nominal.read_text(encoding="utf-8") + "\nimport mpctune.store  # noqa\n", encoding="utf-8"
    )
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    done = _lint(tmp_path, pythonpath=source)
    assert done.returncode == 1, done.stdout[-3000:] + done.stderr[-2000:]
    assert "mpctune.plant is not allowed to import mpctune.store" in done.stdout
    assert "mpctune.plant.nominal -> mpctune.store" in done.stdout
    assert "sqlalchemy" in done.stdout  # the core contract sees the chain to the database
