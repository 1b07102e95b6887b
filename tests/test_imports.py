"""Importing the numerical core has no side effects: no file is created, nothing compiles.

Each check runs in a fresh interpreter with a fresh ``HOME``, ``NUMBA_CACHE_DIR`` and working
directory, records numba's compile events from before the import on, and then lists what
appeared in those folders.  A positive control runs the same harness around one compiled
call, so a harness that could not see a file or a compilation fails too.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

CORE_PACKAGES = [
    "mpctune.plant",
    "mpctune.mpc",
    "mpctune.sim",
    "mpctune.features",
    "mpctune.expert",
    "mpctune.costmodel",
    "mpctune.tuning",
]

_HARNESS = """
import json, sys
from numba.core import event

compiles = []

class _Count(event.Listener):
    def on_start(self, ev):
        compiles.append(str(ev.data.get("dispatcher", "?")))
    def on_end(self, ev):
        pass

event.register("numba:compile", _Count())

{body}

import mpctune
assert mpctune.__file__.startswith({source!r}), mpctune.__file__
import numba
kernels = [
    (name, obj)
    for modname, mod in list(sys.modules.items())
    if modname.startswith("mpctune")
    for name, obj in vars(mod).items()
    if isinstance(obj, numba.core.registry.CPUDispatcher)
]
compiled = sorted({{name for name, k in kernels if k.signatures or k.overloads}})
print(json.dumps({{"compiles": compiles, "kernels": len(kernels), "compiled": compiled}}))
"""


_PACKAGE = Path(__file__).resolve().parents[1] / "backend" / "mpctune"


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {
        str(path.relative_to(root)): (path.stat().st_mtime_ns, path.stat().st_size)
        for path in root.rglob("*")
    }


def _run(tmp_path: Path, body: str) -> tuple[dict[str, object], list[str]]:
    """Run ``body`` in the harness on a copy of the package; (its report, every path
    created under the fresh folders, and created, changed or deleted in the copy)."""
    roots = {name: tmp_path / name for name in ("home", "numba-cache", "cwd")}
    for root in roots.values():
        root.mkdir()
    # A private copy of the package, so that what the import does to the package's own
    # folders (its __pycache__) is seen, and other processes' caches are not.
    source = tmp_path / "src"
    shutil.copytree(_PACKAGE, source / "mpctune", ignore=shutil.ignore_patterns("__pycache__"))
    before = _snapshot(source)
    env = {
        **os.environ,
        "HOME": str(roots["home"]),
        "NUMBA_CACHE_DIR": str(roots["numba-cache"]),
        "PYTHONDONTWRITEBYTECODE": "1",
        "PYTHONPATH": str(source),
    }
    env.pop("MPCTUNE_CACHE_DIR", None)
    env.pop("MPCTUNE_DATABASE_URL", None)
    script = _HARNESS.format(body=textwrap.dedent(body), source=str(source))
    done = subprocess.run(
        [sys.executable, "-c", script],
        cwd=roots["cwd"],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    report = json.loads(done.stdout.strip().splitlines()[-1])
    created = [
        str(path.relative_to(tmp_path)) for root in roots.values() for path in root.rglob("*")
    ]
    after = _snapshot(source)
    changed = [f"src/{name}" for name in set(before) ^ set(after)]
    changed += [f"src/{name}" for name in set(before) & set(after) if before[name] != after[name]]
    return report, sorted(created + changed)


@pytest.mark.parametrize("package", CORE_PACKAGES)
def test_importing_a_core_package_creates_nothing_and_compiles_nothing(
    package: str, tmp_path: Path
) -> None:
    report, created = _run(tmp_path, f"import {package}")
    assert created == []
    assert report["compiles"] == []
    assert report["compiled"] == []
    if package != "mpctune.costmodel":  # the cost model has no compiled kernel
        assert int(str(report["kernels"])) > 0  # the check looked at real kernels


def test_reading_settings_creates_no_folder(tmp_path: Path) -> None:
    _report, created = _run(
        tmp_path,
        """
        from mpctune.settings import load_settings
        settings = load_settings()
        assert settings.database_url.startswith("sqlite:///./data/")
        """,
    )
    assert created == []


def test_the_store_creates_the_sqlite_folder_when_it_opens(tmp_path: Path) -> None:
    from mpctune.store.database import create_store_engine

    folder = tmp_path / "nested" / "data"
    engine = create_store_engine(f"sqlite:///{folder / 'app.db'}")
    engine.dispose()
    assert folder.is_dir()


def test_harness_sees_a_compilation_and_its_cache_files(tmp_path: Path) -> None:
    """Positive control: one cached kernel called inside the harness is seen twice over."""
    module = tmp_path / "control_kernel.py"
    module.write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef plus_one(x):\n    return x + 1.0\n"
    )
    report, created = _run(
        tmp_path,
        f"""
        sys.path.insert(0, {str(tmp_path)!r})
        import mpctune.plant
        from control_kernel import plus_one
        assert plus_one(1.0) == 2.0
        """,
    )
    assert len(report["compiles"]) >= 1  # type: ignore[arg-type]
    assert any(path.endswith(".nbi") for path in created)
